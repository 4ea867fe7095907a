-- The learning samples of selection's own candidates (docs/learning.md, "Training on selection's
-- candidates"): every cloud_pairs row of a scene whose object has a split, with the class the
-- picker should learn — the true Q's class where the pair is truly collision-free with force
-- closure, 'bad' (0) otherwise — the true Q, and success: 1 / 0 where a simulated lift decided it,
-- 0 where an exact check already failed (collision or no force closure), NULL where a true pair
-- was not lifted (the masked loss leaves it out); simulated: whether a simulated lift decided it
-- (TrainConfig.lifts_every_epoch draws those into every epoch). Ordered by (scene_id, pair_id).
SELECT
    cp.scene_id,
    cp.object_id,
    cp.pair_id,
    s.split,
    CAST(CASE WHEN cp.collision_free AND cp.force_closure THEN cp.label ELSE 0 END AS TINYINT)
        AS label,
    cp.score,
    CASE
        WHEN NOT (cp.collision_free AND cp.force_closure) THEN 0.0
        WHEN cp.success IS NOT NULL THEN CAST(cp.success AS DOUBLE)
    END AS success,
    cp.lift_stratum IS NOT NULL AS simulated
FROM cloud_pairs cp
JOIN splits s ON s.object_id = cp.object_id AND s.split_set = 'default'
ORDER BY cp.scene_id, cp.pair_id;
