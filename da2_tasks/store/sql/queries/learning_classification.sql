-- Classification metrics of one model on one split (docs/spec.md §8), from predictions joined with
-- pair_scores: accuracy, balanced accuracy (mean per-class recall), per-class precision and
-- recall, the dangerous rate P(true bad | predicted good), and the majority-class baseline's
-- accuracy (its balanced accuracy is 1/3 by definition). Predicted class = arg max p
-- (ties to the better class never matter in practice: p are continuous).
-- (prediction_confusion: views_stats.sql, predictions counted per (truth, predicted) class)
WITH p AS (
    SELECT truth, predicted, n_pairs
    FROM prediction_confusion
    WHERE model_id = $model_id AND split = $split
),
per_class AS (
    SELECT
        c.label,
        CAST(coalesce(sum(p.n_pairs) FILTER (WHERE p.truth = c.label), 0) AS BIGINT) AS support,
        CAST(coalesce(sum(p.n_pairs) FILTER (WHERE p.predicted = c.label), 0) AS BIGINT)
            AS n_predicted,
        CAST(coalesce(sum(p.n_pairs) FILTER (WHERE p.truth = c.label AND p.predicted = c.label),
                      0) AS BIGINT) AS n_correct
    FROM (SELECT range AS label FROM range(0, 3)) c CROSS JOIN p
    GROUP BY c.label
),
totals AS (
    SELECT
        CAST(coalesce(sum(n_pairs), 0) AS BIGINT) AS n_pairs,
        CAST(sum(n_pairs) FILTER (WHERE truth = predicted) AS DOUBLE) AS n_right,
        CAST(sum(n_pairs) FILTER (WHERE predicted = 2 AND truth = 0) AS DOUBLE) AS n_dangerous,
        CAST(sum(n_pairs) FILTER (WHERE predicted = 2) AS DOUBLE) AS n_predicted_good
    FROM p
)
SELECT
    (SELECT n_pairs FROM totals) AS n_pairs,
    (SELECT coalesce(n_right, 0) / nullif(n_pairs, 0) FROM totals) AS accuracy,
    avg(n_correct / nullif(support, 0)) AS balanced_accuracy,
    max(n_correct / nullif(n_predicted, 0)) FILTER (WHERE label = 0) AS precision_bad,
    max(n_correct / nullif(n_predicted, 0)) FILTER (WHERE label = 1) AS precision_medium,
    max(n_correct / nullif(n_predicted, 0)) FILTER (WHERE label = 2) AS precision_good,
    max(n_correct / nullif(support, 0)) FILTER (WHERE label = 0) AS recall_bad,
    max(n_correct / nullif(support, 0)) FILTER (WHERE label = 1) AS recall_medium,
    max(n_correct / nullif(support, 0)) FILTER (WHERE label = 2) AS recall_good,
    (SELECT coalesce(n_dangerous, 0) / n_predicted_good FROM totals) AS dangerous_rate,
    max(support) / nullif(sum(support), 0) AS majority_accuracy
FROM per_class;
