-- Distributions of the dexterity measures over the kept pairs: ω, σ_m [m], log10 λ_min [log10 m²]
-- (λ_min spans decades; the ε guard is at log10 ε) and cos θ_G. $bins equal bins per measure
-- between its minimum and maximum; empty bins are listed with 0.
WITH measure_values AS (
    SELECT 'omega' AS measure, omega AS value FROM pairs
    UNION ALL SELECT 'msv', msv FROM pairs
    UNION ALL SELECT 'log10_lambda_min', log10(lambda_min) FROM pairs WHERE lambda_min > 0
    UNION ALL SELECT 'cos_theta_g', cos_theta_g FROM pairs
),
ranges AS (
    SELECT measure, min(value) AS lo, max(value) AS hi FROM measure_values GROUP BY measure
),
counts AS (
    SELECT v.measure,
           coalesce(least(CAST(floor((v.value - r.lo) / nullif(r.hi - r.lo, 0) * $bins) AS BIGINT),
                          $bins - 1), 0) AS bin,
           count(*) AS n_pairs
    FROM measure_values v JOIN ranges r USING (measure)
    GROUP BY ALL
),
bins AS (SELECT range AS bin FROM range(0, $bins))
SELECT
    r.measure,
    b.bin,
    r.lo + (r.hi - r.lo) * b.bin / $bins AS bin_lo,
    r.lo + (r.hi - r.lo) * (b.bin + 1) / $bins AS bin_hi,
    coalesce(c.n_pairs, 0) AS n_pairs
FROM ranges r
CROSS JOIN bins b
LEFT JOIN counts c ON c.measure = r.measure AND c.bin = b.bin
ORDER BY r.measure, b.bin;
