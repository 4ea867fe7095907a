-- Force-optimised payload by ω-tercile (pair_physics joined to pairs): how many pairs of each
-- tercile hold the configured payload (payload_ok), and the quartiles of max_payload_kg [kg].
SELECT
    tercile, n_pairs, share_feasible, share_payload_ok,
    max_payload_kg_q1, max_payload_kg_median, max_payload_kg_q3
FROM payload_tercile_stats  -- views_stats.sql
ORDER BY tercile;
