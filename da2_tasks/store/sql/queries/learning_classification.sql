-- Classification metrics of one model on one split (docs/spec.md §8), from predictions joined with
-- pair_scores: accuracy, balanced accuracy (mean per-class recall), per-class precision and
-- recall, the dangerous rate P(true bad | predicted good), and the majority-class baseline's
-- accuracy (its balanced accuracy is 1/3 by definition). Predicted class = arg max p
-- (ties to the better class never matter in practice: p are continuous).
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
per_class AS (
    SELECT
        c.label,
        count(*) FILTER (WHERE p.truth = c.label) AS support,
        count(*) FILTER (WHERE p.predicted = c.label) AS n_predicted,
        count(*) FILTER (WHERE p.truth = c.label AND p.predicted = c.label) AS n_correct
    FROM (SELECT range AS label FROM range(0, 3)) c CROSS JOIN p
    GROUP BY c.label
)
SELECT
    (SELECT count(*) FROM p) AS n_pairs,
    (SELECT avg(CAST(truth = predicted AS DOUBLE)) FROM p) AS accuracy,
    avg(n_correct / nullif(support, 0)) AS balanced_accuracy,
    max(n_correct / nullif(n_predicted, 0)) FILTER (WHERE label = 0) AS precision_bad,
    max(n_correct / nullif(n_predicted, 0)) FILTER (WHERE label = 1) AS precision_medium,
    max(n_correct / nullif(n_predicted, 0)) FILTER (WHERE label = 2) AS precision_good,
    max(n_correct / nullif(support, 0)) FILTER (WHERE label = 0) AS recall_bad,
    max(n_correct / nullif(support, 0)) FILTER (WHERE label = 1) AS recall_medium,
    max(n_correct / nullif(support, 0)) FILTER (WHERE label = 2) AS recall_good,
    (SELECT avg(CAST(truth = 0 AS DOUBLE)) FROM p WHERE predicted = 2) AS dangerous_rate,
    max(support) / nullif(sum(support), 0) AS majority_accuracy
FROM per_class;
