-- The closed-loop report (docs/spec.md §8, the paper's Table II without a robot): per selection method,
-- the share of scenes whose selected pair is collision-free on the mesh, in force closure, and
-- truly "good" (collision-free, force closure and true label 2). A scene without a feasible
-- pair counts as a failure in every column. $scene_ids: the scenes of the run to report (a list).
SELECT
    method,
    count(*) AS scenes,
    count(*) FILTER (WHERE status = 'ok') AS selected,
    round(100.0 * avg(collision_free::INT), 1) AS pct_collision_free,
    round(100.0 * avg(force_closure::INT), 1) AS pct_force_closure,
    round(100.0 * avg(good::INT), 1) AS pct_good,
    round(100.0 * avg((collision_free AND force_closure)::INT), 1) AS pct_free_and_closure,
    round(avg(score), 3) AS mean_true_q,
    round(avg(seconds), 2) AS mean_seconds
FROM selection_checks
WHERE list_contains($scene_ids, scene_id)
GROUP BY method
ORDER BY CASE method WHEN 'model' THEN 0 WHEN 'analytic' THEN 1 ELSE 2 END;
