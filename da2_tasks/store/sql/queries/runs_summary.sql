-- Every pipeline run, latest first: preset, seed, config hash, code version, timing, counts and
-- the full configuration as JSON.
SELECT
    run_id, preset, meshes, seed, config_hash, code_version, started_at, finished_at,
    n_objects, n_ok, n_rejected, n_tasks, n_executed, n_failed, config_json
FROM runs
ORDER BY finished_at DESC, run_id;
