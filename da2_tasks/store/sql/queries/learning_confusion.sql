-- The 3×3 confusion matrix of one model on one split (docs/spec.md §8): rows = truth, columns =
-- prediction (arg max p); every (truth, predicted) cell listed, empty ones with 0.
-- (prediction_confusion: views_stats.sql, predictions counted per (truth, predicted) class)
WITH p AS (
    SELECT truth, predicted, n_pairs
    FROM prediction_confusion
    WHERE model_id = $model_id AND split = $split
),
cells AS (
    SELECT t.range AS truth, q.range AS predicted FROM range(0, 3) t CROSS JOIN range(0, 3) q
)
SELECT
    c.truth,
    c.predicted,
    ['bad', 'medium', 'good'][c.truth + 1] AS truth_name,
    ['bad', 'medium', 'good'][c.predicted + 1] AS predicted_name,
    CAST(coalesce(sum(p.n_pairs), 0) AS BIGINT) AS n_pairs
FROM cells c
LEFT JOIN p ON p.truth = c.truth AND p.predicted = c.predicted
GROUP BY ALL
ORDER BY c.truth, c.predicted;
