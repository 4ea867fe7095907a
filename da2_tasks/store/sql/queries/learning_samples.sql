-- The learning samples (docs/spec.md §7–§8): every usable (scene, pair) of a rendered scene whose object
-- has a split, with its split, label and combined score Q (pair_scores: thresholds and max σ_m
-- from the training split). Ordered by (scene_id, pair_id); the loader keeps those whose voxel
-- crops hold ≥ min_points points.
SELECT
    sp.scene_id,
    sp.object_id,
    sp.pair_id,
    s.split,
    ps.label,
    ps.score
FROM scene_pairs sp
JOIN scenes sc USING (scene_id)
JOIN splits s ON s.object_id = sp.object_id AND s.split_set = 'default'
JOIN pair_scores ps ON ps.object_id = sp.object_id AND ps.pair_id = sp.pair_id
WHERE sp.usable AND sc.status = 'ok'
ORDER BY sp.scene_id, sp.pair_id;
