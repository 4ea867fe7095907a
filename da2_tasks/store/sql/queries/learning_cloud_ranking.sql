-- Per-scene ranking of selection's own candidates by a model (cloud_predictions joined with
-- cloud_pairs), judged by success (collision-free ∧ force closure ∧ lifted), over the candidates
-- whose success is known: the lifted sample of the true pairs and every pair an exact check
-- rejects. Methods: 'model' ranks by its score (P(success), else P(good)), 'analytic' as
-- selection's analytic-from-cloud does (the cloud's own force closure first, then its Q),
-- 'random' by the seeded tie_break alone. Per scene: the success rate of the top-1, the precision of success among the
-- top $k, and the average precision of success (mean over the successes of i / rank_i; NULL
-- without one). Ties are broken by the seeded tie_break, never by pair_id.
WITH base AS (
    SELECT
        p.model_id, p.split, p.scene_id, p.object_id, p.pair_id, p.score, p.tie_break,
        c.analytic_force_closure, c.analytic_score,
        CASE WHEN NOT (c.collision_free AND c.force_closure) THEN FALSE ELSE c.success END
            AS success
    FROM cloud_predictions p
    JOIN cloud_pairs c USING (scene_id, pair_id)
    WHERE p.model_id = $model_id AND p.split = $split
),
scored AS (
    SELECT 'model' AS method, scene_id, object_id, success, 0.0 AS first, score AS key,
        tie_break FROM base
    WHERE success IS NOT NULL
    UNION ALL
    SELECT 'analytic', scene_id, object_id, success, CAST(analytic_force_closure AS DOUBLE),
        coalesce(analytic_score, -1e9), tie_break FROM base
    WHERE success IS NOT NULL
    UNION ALL
    SELECT 'random', scene_id, object_id, success, 0.0, 0.0, tie_break FROM base
    WHERE success IS NOT NULL
),
ranked AS (
    SELECT *, row_number() OVER (
        PARTITION BY method, scene_id ORDER BY first DESC, key DESC, tie_break
    ) AS rank
    FROM scored
),
per_scene AS (
    SELECT
        method,
        scene_id,
        any_value(object_id) AS object_id,
        count(*) AS n_pairs,
        avg(CAST(success AS DOUBLE)) AS success_fraction,
        max(CAST(success AS DOUBLE)) FILTER (WHERE rank = 1) AS top1_success,
        list(rank ORDER BY rank) FILTER (WHERE success) AS success_ranks
    FROM ranked
    GROUP BY method, scene_id
)
SELECT
    method,
    scene_id,
    object_id,
    n_pairs,
    success_fraction,
    top1_success,
    CASE WHEN $k >= 1 THEN
        CAST(len(list_filter(coalesce(success_ranks, []), lambda r: r <= $k)) AS DOUBLE)
        / CAST(least($k, n_pairs) AS DOUBLE)
    END AS top_k_precision,
    list_avg(list_transform(success_ranks, lambda r, i: i / r)) AS average_precision
FROM per_scene
ORDER BY method, scene_id;
