-- Average precision of "good" vs the rest (issue 20 item 6; GraspGen judges its discriminator
-- so) per scene, for one model and split, beside the references on the same pairs (the
-- methods of prediction_rankings: 'model' by P(good), 'random', 'oracle' by the true Q,
-- 'analytic-cloud'): the mean over the scene's good pairs of the precision at each one's rank,
-- i / rank_i for the i-th good pair (ties broken by the seeded tie_break, never by pair_id).
-- NULL for a scene without a good pair.
SELECT
    method,
    scene_id,
    object_id,
    n_pairs,
    good_fraction,
    list_avg(list_transform(good_ranks, lambda r, i: i / r)) AS average_precision
FROM prediction_rankings
WHERE model_id = $model_id AND split = $split
ORDER BY method, scene_id;
