-- ROC AUC of each paper measure for payload_ok (the Mann–Whitney statistic: the probability
-- that a random pair holding the payload scores higher than a random pair that does not, ties
-- counted half). Measures are oriented higher = better: q_for = 1 − ω, msv = σ_m,
-- q_tor = cos θ_G, score = Q. NULL when all pairs share one payload_ok value. Computed by
-- the view payload_measure_auc (views_stats.sql).
SELECT measure, n_pos, n_neg, auc
FROM payload_measure_auc
ORDER BY CASE measure WHEN 'q_for' THEN 0 WHEN 'msv' THEN 1 WHEN 'q_tor' THEN 2 ELSE 3 END;
