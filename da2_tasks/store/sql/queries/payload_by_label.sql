-- Force-optimised payload by the paper's class label (pair_scores: 0 bad, 1 medium, 2 good):
-- the share of pairs holding the configured payload and the quartiles of max_payload_kg [kg].
SELECT
    s.label,
    count(*) AS n_pairs,
    avg(CAST(x.feasible AS INTEGER)) AS share_feasible,
    avg(CAST(x.payload_ok AS INTEGER)) AS share_payload_ok,
    quantile_cont(x.max_payload_kg, 0.25) AS max_payload_kg_q1,
    quantile_cont(x.max_payload_kg, 0.5) AS max_payload_kg_median,
    quantile_cont(x.max_payload_kg, 0.75) AS max_payload_kg_q3
FROM pair_scores s
JOIN pair_physics x USING (object_id, pair_id)
GROUP BY s.label
ORDER BY s.label;
