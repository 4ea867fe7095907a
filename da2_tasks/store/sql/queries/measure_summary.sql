-- Summary of each dexterity measure over the kept pairs: count, mean and quantiles.
-- λ_min is given as is [m²] (its histogram uses log10).
WITH measure_values AS (
    SELECT 'omega' AS measure, omega AS value FROM pairs
    UNION ALL SELECT 'msv', msv FROM pairs
    UNION ALL SELECT 'lambda_min', lambda_min FROM pairs
    UNION ALL SELECT 'cos_theta_g', cos_theta_g FROM pairs
)
SELECT
    measure,
    count(value) AS n,
    min(value) AS min,
    quantile_cont(value, 0.05) AS p05,
    quantile_cont(value, 0.5) AS median,
    quantile_cont(value, 0.95) AS p95,
    max(value) AS max,
    avg(value) AS mean
FROM measure_values
GROUP BY measure
ORDER BY list_position(['omega', 'msv', 'lambda_min', 'cos_theta_g'], measure);
