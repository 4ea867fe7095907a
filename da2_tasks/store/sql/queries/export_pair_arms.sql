-- The kept pairs of object $object_id with both arms' grasps (object frame): poses
-- (T_object_tcp, row-major), contacts and outward normals, in pair_id order.
SELECT
    p.pair_id, p.grasp_a, p.grasp_b, p.omega, p.msv, p.lambda_min, p.cos_theta_g, p.tercile,
    ga.pose AS pose_a, ga.contact1 AS contact1_a, ga.contact2 AS contact2_a,
    ga.normal1 AS normal1_a, ga.normal2 AS normal2_a,
    gb.pose AS pose_b, gb.contact1 AS contact1_b, gb.contact2 AS contact2_b,
    gb.normal1 AS normal1_b, gb.normal2 AS normal2_b
FROM pairs p
JOIN grasps ga ON ga.object_id = $object_id AND ga.grasp_id = p.grasp_a
JOIN grasps gb ON gb.object_id = $object_id AND gb.grasp_id = p.grasp_b
WHERE p.object_id = $object_id
ORDER BY p.pair_id;
