-- The 3×3 confusion matrix of one model on one split (docs/spec.md §8): rows = truth, columns =
-- prediction (arg max p); every (truth, predicted) cell listed, empty ones with 0.
WITH p AS (
    SELECT
        ps.label AS truth,
        CASE WHEN pr.p_good >= pr.p_medium AND pr.p_good >= pr.p_bad THEN 2
             WHEN pr.p_medium >= pr.p_bad THEN 1
             ELSE 0 END AS predicted
    FROM predictions pr
    JOIN pair_scores ps USING (object_id, pair_id)
    WHERE pr.model_id = $model_id AND pr.split = $split
),
cells AS (
    SELECT t.range AS truth, q.range AS predicted FROM range(0, 3) t CROSS JOIN range(0, 3) q
)
SELECT
    c.truth,
    c.predicted,
    ['bad', 'medium', 'good'][c.truth + 1] AS truth_name,
    ['bad', 'medium', 'good'][c.predicted + 1] AS predicted_name,
    count(p.truth) AS n_pairs
FROM cells c
LEFT JOIN p ON p.truth = c.truth AND p.predicted = c.predicted
GROUP BY ALL
ORDER BY c.truth, c.predicted;
