-- Simulated lifts of object $object_id's kept pairs (the physics stage's pair_lifts table):
-- success 1/0 per simulated pair, with both arms' grasp ids, in pair_id order.
SELECT p.pair_id, p.grasp_a, p.grasp_b, CAST(l.success AS TINYINT) AS success
FROM pair_lifts l
JOIN pairs p ON p.object_id = l.object_id AND p.pair_id = l.pair_id
WHERE l.object_id = $object_id
ORDER BY p.pair_id;
