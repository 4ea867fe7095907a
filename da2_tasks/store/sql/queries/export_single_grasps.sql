-- The single grasps of object $object_id (object frame), with how many kept pairs use each and
-- the best combined score among them (NULL when no kept pair uses it), in grasp_id order.
WITH arms AS (
    SELECT grasp_a AS grasp_id, score FROM pair_scores WHERE object_id = $object_id
    UNION ALL
    SELECT grasp_b, score FROM pair_scores WHERE object_id = $object_id
),
usage AS (
    SELECT grasp_id, count(*) AS n_pairs, max(score) AS best_score FROM arms GROUP BY grasp_id
)
SELECT g.grasp_id, g.pose, g.contact1, g.contact2, g.width_m, g.cone_tan,
       coalesce(u.n_pairs, 0) AS n_pairs, u.best_score
FROM grasps g
LEFT JOIN usage u USING (grasp_id)
WHERE g.object_id = $object_id
ORDER BY g.grasp_id;
