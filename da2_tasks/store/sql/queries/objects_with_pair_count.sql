-- Objects with exactly $n kept pairs, each with its pairs' ω and σ_m sorted ascending: measures
-- that do not depend on the frame, so an imported file's pairs can be matched to an object
-- already in the warehouse (the same exported grasps).
SELECT object_id, list(omega ORDER BY omega) AS omega, list(msv ORDER BY msv) AS msv
FROM pairs
GROUP BY object_id
HAVING count(*) = $n
ORDER BY object_id;
