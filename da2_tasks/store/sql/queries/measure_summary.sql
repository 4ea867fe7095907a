-- Summary of each dexterity measure over the kept pairs: count, mean and quantiles.
-- λ_min is given as is [m²] (its histogram uses log10).
SELECT measure, n, min, p05, median, p95, max, mean
FROM pair_measure_stats  -- views_stats.sql
WHERE measure IN ('omega', 'msv', 'lambda_min', 'cos_theta_g')
ORDER BY list_position(['omega', 'msv', 'lambda_min', 'cos_theta_g'], measure);
