-- Per-scene ranking metrics (docs/spec.md §8) of one model beside the references on the same pairs:
-- method 'model' ranks by P(good), 'random' by the seeded tie_break alone, 'oracle' by the true
-- Q, and 'analytic-cloud' by that reference's P(good) when its predictions rows exist (model_id
-- 'analytic-cloud'). Ties are broken by the seeded tie_break, never by pair_id: pair_id is
-- ordered by (tercile, ω), so a stable sort on tied scores would leak the label (the docs/spec.md §8
-- trap). Per scene: top-1 "good", precision of "good" among the top $k, regret@1 = max Q −
-- Q(top-1), Spearman ρ between the method's rank and the rank of Q, and the average precision
-- of "good" against the rest (issue 20 item 6; GraspGen judges its discriminator so): the mean
-- over the scene's good pairs of the precision at each one's rank, i / rank_i for the i-th good
-- pair (NULL for a scene without a good pair).
-- (prediction_rankings: views_stats.sql, the per-scene metrics that do not depend on k and
-- the ranks of the good pairs: top-k precision = good pairs among the first min(k, n) ranks)
SELECT
    method,
    scene_id,
    object_id,
    n_pairs,
    good_fraction,
    top1_good,
    CASE WHEN $k >= 1 THEN
        CAST(len(list_filter(coalesce(good_ranks, []), lambda r: r <= $k)) AS DOUBLE)
        / CAST(least($k, n_pairs) AS DOUBLE)
    END AS top_k_precision,
    regret_at_1,
    spearman,
    list_avg(list_transform(good_ranks, lambda r, i: i / r)) AS average_precision
FROM prediction_rankings
WHERE model_id = $model_id AND split = $split
ORDER BY method, scene_id;
