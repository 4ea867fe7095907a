-- Objects with exactly $n kept pairs whose sorted ω and σ_m may equal an imported file's within
-- $tol: each with its pairs' ω and σ_m sorted ascending (measures that do not depend on the
-- frame, so an imported file's pairs can be matched to an object already in the warehouse, the
-- same exported grasps). Candidates only: sorted lists equal elementwise within $tol (numpy's
-- isclose, rtol 0, NaN equal to NaN) have their first and last values so too, so an object whose
-- min or max of ω or σ_m ($omega_min, $omega_max, $msv_min, $msv_max: the file's) differs by
-- more than $tol is left out (object_pair_fingerprints: views_stats.sql); the caller compares
-- the lists (da2_tasks/interop/da2_h5.py same_pairs_object).
WITH wanted AS (
    SELECT object_id
    FROM object_pair_fingerprints
    WHERE n_pairs = $n
      AND (omega_min = $omega_min OR abs(omega_min - $omega_min) <= $tol)
      AND (omega_max = $omega_max OR abs(omega_max - $omega_max) <= $tol)
      AND (msv_min = $msv_min OR abs(msv_min - $msv_min) <= $tol)
      AND (msv_max = $msv_max OR abs(msv_max - $msv_max) <= $tol)
)
SELECT p.object_id, list(p.omega ORDER BY p.omega) AS omega, list(p.msv ORDER BY p.msv) AS msv
FROM pairs p
SEMI JOIN wanted w USING (object_id)
GROUP BY p.object_id
ORDER BY p.object_id;
