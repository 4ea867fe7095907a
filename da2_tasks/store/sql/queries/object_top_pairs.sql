-- The $k best pairs of object $object_id by combined score (ties by pair_id), with both grasps'
-- poses (T_object_tcp, row-major) and how the top-k reuse each grasp: uses_* counts the top-k
-- pairs holding that grasp, use_index_* is this pair's place among them (0 = best), for the
-- sphere markers of the paper's Fig. 1.
WITH ranked AS (
    SELECT pair_id, grasp_a, grasp_b, score, label, omega, msv, cos_theta_g,
           row_number() OVER (ORDER BY score DESC NULLS LAST, pair_id) AS rank
    FROM pair_scores
    WHERE object_id = $object_id
    QUALIFY rank <= $k
),
arms AS (
    SELECT rank, 'a' AS arm, grasp_a AS grasp_id FROM ranked
    UNION ALL
    SELECT rank, 'b' AS arm, grasp_b AS grasp_id FROM ranked
),
reuse AS (
    SELECT rank, arm, grasp_id,
           count(*) OVER (PARTITION BY grasp_id) AS n_uses,
           row_number() OVER (PARTITION BY grasp_id ORDER BY rank, arm) - 1 AS use_index
    FROM arms
)
SELECT
    r.rank,
    r.pair_id,
    r.grasp_a,
    r.grasp_b,
    r.score,
    r.label,
    r.omega,
    r.msv,
    r.cos_theta_g,
    ga.pose AS pose_a,
    gb.pose AS pose_b,
    ua.n_uses AS uses_a,
    ub.n_uses AS uses_b,
    ua.use_index AS use_index_a,
    ub.use_index AS use_index_b
FROM ranked r
JOIN grasps ga ON ga.object_id = $object_id AND ga.grasp_id = r.grasp_a
JOIN grasps gb ON gb.object_id = $object_id AND gb.grasp_id = r.grasp_b
JOIN reuse ua ON ua.rank = r.rank AND ua.arm = 'a'
JOIN reuse ub ON ub.rank = r.rank AND ub.arm = 'b'
ORDER BY r.rank;
