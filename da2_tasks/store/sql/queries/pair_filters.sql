-- How the pair filters of docs/spec.md §5 acted, summed over objects (pair_stats): candidates, TCP
-- centres too close, ω ≥ 1, λ_min < ε (the rank-deficiency guard), force-closure pairs, gripper
-- collisions replaced, pairs kept; and how many objects lost any pair to ε.
SELECT
    count(*) AS n_objects,
    CAST(coalesce(sum(n_candidates), 0) AS BIGINT) AS n_candidates,
    CAST(coalesce(sum(n_too_close), 0) AS BIGINT) AS n_too_close,
    CAST(coalesce(sum(n_omega_fail), 0) AS BIGINT) AS n_omega_fail,
    CAST(coalesce(sum(n_lambda_fail), 0) AS BIGINT) AS n_lambda_fail,
    count(*) FILTER (WHERE n_lambda_fail > 0) AS n_objects_lambda_fail,
    CAST(coalesce(sum(n_force_closure), 0) AS BIGINT) AS n_force_closure,
    CAST(coalesce(sum(n_gripper_collisions_replaced), 0) AS BIGINT) AS n_gripper_collisions_replaced,
    CAST(coalesce(sum(n_kept), 0) AS BIGINT) AS n_kept
FROM pair_stats;
