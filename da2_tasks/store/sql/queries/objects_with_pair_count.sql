-- Objects with exactly $n kept pairs, each with its pairs' ω and σ_m sorted ascending: measures
-- that do not depend on the frame, so an imported file's pairs can be matched to an object
-- already in the warehouse (the same exported grasps).
WITH wanted AS (SELECT object_id FROM object_pair_counts WHERE n_pairs = $n)
SELECT p.object_id, list(p.omega ORDER BY p.omega) AS omega, list(p.msv ORDER BY p.msv) AS msv
FROM pairs p
SEMI JOIN wanted w USING (object_id)
GROUP BY p.object_id
ORDER BY p.object_id;
