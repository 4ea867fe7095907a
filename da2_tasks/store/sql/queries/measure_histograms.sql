-- Distributions of the dexterity measures over the kept pairs: ω, σ_m [m], log10 λ_min [log10 m²]
-- (λ_min spans decades; the ε guard is at log10 ε) and cos θ_G. $bins equal bins per measure
-- between its minimum and maximum; empty bins are listed with 0.
-- Each measure's range from pair_measure_stats (views_stats.sql), then one pass over the pairs
-- (GROUPING SETS: the four measures' counts in one scan, not four).
WITH ranges AS (
    SELECT measure, min AS lo, max AS hi
    FROM pair_measure_stats
    WHERE measure IN ('omega', 'msv', 'log10_lambda_min', 'cos_theta_g') AND n_rows > 0
),
r AS (
    SELECT
        any_value(lo) FILTER (WHERE measure = 'omega') AS omega_lo,
        any_value(hi) FILTER (WHERE measure = 'omega') AS omega_hi,
        any_value(lo) FILTER (WHERE measure = 'msv') AS msv_lo,
        any_value(hi) FILTER (WHERE measure = 'msv') AS msv_hi,
        any_value(lo) FILTER (WHERE measure = 'log10_lambda_min') AS lambda_lo,
        any_value(hi) FILTER (WHERE measure = 'log10_lambda_min') AS lambda_hi,
        any_value(lo) FILTER (WHERE measure = 'cos_theta_g') AS cos_lo,
        any_value(hi) FILTER (WHERE measure = 'cos_theta_g') AS cos_hi
    FROM ranges
),
binned AS (
    SELECT
        coalesce(least(CAST(floor((p.omega - r.omega_lo) / nullif(r.omega_hi - r.omega_lo, 0)
                                  * $bins) AS BIGINT), $bins - 1), 0) AS omega_bin,
        coalesce(least(CAST(floor((p.msv - r.msv_lo) / nullif(r.msv_hi - r.msv_lo, 0)
                                  * $bins) AS BIGINT), $bins - 1), 0) AS msv_bin,
        CASE WHEN p.lambda_min > 0 THEN
            coalesce(least(CAST(floor((log10(p.lambda_min) - r.lambda_lo)
                                      / nullif(r.lambda_hi - r.lambda_lo, 0) * $bins) AS BIGINT),
                           $bins - 1), 0) END AS lambda_bin,
        coalesce(least(CAST(floor((p.cos_theta_g - r.cos_lo) / nullif(r.cos_hi - r.cos_lo, 0)
                                  * $bins) AS BIGINT), $bins - 1), 0) AS cos_bin
    FROM pair_measures p CROSS JOIN r
),
counts AS (
    SELECT CASE WHEN GROUPING(omega_bin) = 0 THEN 'omega'
                WHEN GROUPING(msv_bin) = 0 THEN 'msv'
                WHEN GROUPING(lambda_bin) = 0 THEN 'log10_lambda_min'
                ELSE 'cos_theta_g' END AS measure,
           coalesce(omega_bin, msv_bin, lambda_bin, cos_bin) AS bin,
           count(*) AS n_pairs
    FROM binned
    GROUP BY GROUPING SETS ((omega_bin), (msv_bin), (lambda_bin), (cos_bin))
    HAVING GROUPING(lambda_bin) = 1 OR lambda_bin IS NOT NULL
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
