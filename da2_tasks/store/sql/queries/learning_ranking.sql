-- Per-scene ranking metrics (docs/spec.md §8) of one model beside the references on the same pairs:
-- method 'model' ranks by P(good), 'random' by the seeded tie_break alone, 'oracle' by the true
-- Q, and 'analytic-cloud' by that reference's P(good) when its predictions rows exist (model_id
-- 'analytic-cloud'). Ties are broken by the seeded tie_break, never by pair_id: pair_id is
-- ordered by (tercile, ω), so a stable sort on tied scores would leak the label (the docs/spec.md §8
-- trap). Per scene: top-1 "good", precision of "good" among the top $k, regret@1 = max Q −
-- Q(top-1), Spearman ρ between the method's rank and the rank of Q.
WITH base AS (
    SELECT pr.scene_id, pr.object_id, pr.pair_id, pr.p_good, pr.tie_break, ps.label, ps.score
    FROM predictions pr
    JOIN pair_scores ps USING (object_id, pair_id)
    WHERE pr.model_id = $model_id AND pr.split = $split
),
analytic AS (
    SELECT b.scene_id, b.object_id, b.pair_id, a.p_good, b.tie_break, b.label, b.score
    FROM base b
    JOIN predictions a
      ON a.model_id = 'analytic-cloud' AND a.scene_id = b.scene_id AND a.pair_id = b.pair_id
),
scored AS (
    SELECT 'model' AS method, scene_id, object_id, label, score, p_good AS key, tie_break FROM base
    UNION ALL
    SELECT 'random', scene_id, object_id, label, score, 0.0, tie_break FROM base
    UNION ALL
    SELECT 'oracle', scene_id, object_id, label, score, score, tie_break FROM base
    UNION ALL
    SELECT 'analytic-cloud', scene_id, object_id, label, score, p_good, tie_break FROM analytic
),
ranked AS (
    SELECT
        *,
        row_number() OVER (PARTITION BY method, scene_id ORDER BY key DESC, tie_break) AS rank,
        row_number() OVER (PARTITION BY method, scene_id ORDER BY score DESC, tie_break)
            AS q_rank
    FROM scored
)
SELECT
    method,
    scene_id,
    any_value(object_id) AS object_id,
    count(*) AS n_pairs,
    avg(CAST(label = 2 AS DOUBLE)) AS good_fraction,
    max(CAST(label = 2 AS DOUBLE)) FILTER (WHERE rank = 1) AS top1_good,
    avg(CAST(label = 2 AS DOUBLE)) FILTER (WHERE rank <= $k) AS top_k_precision,
    max(score) - max(score) FILTER (WHERE rank = 1) AS regret_at_1,
    corr(CAST(rank AS DOUBLE), CAST(q_rank AS DOUBLE)) AS spearman
FROM ranked
GROUP BY method, scene_id
ORDER BY method, scene_id;
