-- Force-optimised payload by ω-tercile (pair_physics joined to pairs): how many pairs of each
-- tercile hold the configured payload (payload_ok), and the quartiles of max_payload_kg [kg].
SELECT
    p.tercile,
    count(*) AS n_pairs,
    avg(CAST(x.feasible AS INTEGER)) AS share_feasible,
    avg(CAST(x.payload_ok AS INTEGER)) AS share_payload_ok,
    quantile_cont(x.max_payload_kg, 0.25) AS max_payload_kg_q1,
    quantile_cont(x.max_payload_kg, 0.5) AS max_payload_kg_median,
    quantile_cont(x.max_payload_kg, 0.75) AS max_payload_kg_q3
FROM pairs p
JOIN pair_physics x USING (object_id, pair_id)
GROUP BY p.tercile
ORDER BY p.tercile;
