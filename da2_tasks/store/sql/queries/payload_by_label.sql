-- Force-optimised payload by the paper's class label (pair_scores: 0 bad, 1 medium, 2 good):
-- the share of pairs holding the configured payload and the quartiles of max_payload_kg [kg].
SELECT
    label, n_pairs, share_feasible, share_payload_ok,
    max_payload_kg_q1, max_payload_kg_median, max_payload_kg_q3
FROM payload_label_stats  -- views_stats.sql
ORDER BY label;
