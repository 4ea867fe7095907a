-- Closed-loop success per method (docs/learning.md, "Closed loop in simulation"; issue 20 item 5):
-- over the scenes $scene_ids, the share whose pick succeeded — collision-free on the mesh, in force
-- closure, and lifted in MuJoCo — with a seeded bootstrap 95 % interval over OBJECTS ($n_boot
-- draws, seed $seed: each draw takes as many objects as there are, with replacement, and averages
-- over their scenes; the draws are the same for every method, objects numbered by object_id), and
-- where picks fail: the first failure that applies (bad_cloud / no_pair: selection found nothing,
-- collision: with the mesh, table or other gripper, no_contact or no_closure: no force closure on
-- the true contacts, slip: the simulated lift failed). A model is a method per model_id.
-- The draws hash a string (seed, draw, slot): DuckDB's hash of integers has correlated low bits
-- (hash(s, d, slot) % 6 took only even or only odd objects within a draw).
WITH picks AS (
    SELECT method, coalesce(model_id, '') AS model_id, scene_id, object_id, success,
           collision_free, force_closure, failure, score, max_payload_kg
    FROM selection_checks
    WHERE list_contains($scene_ids, scene_id)
),
objects AS (
    SELECT method, model_id, object_id,
           sum(success::INT) AS hits, count(*) AS n,
           dense_rank() OVER (PARTITION BY method, model_id ORDER BY object_id) - 1 AS k
    FROM picks
    GROUP BY method, model_id, object_id
),
methods AS (
    SELECT method, model_id, count(*) AS n_objects FROM objects GROUP BY method, model_id
),
draws AS (
    SELECT m.method, m.model_id, d.draw,
           (hash(concat_ws(':', 'bootstrap', $seed, d.draw, s.slot)) % m.n_objects)::BIGINT AS k
    FROM methods m
    CROSS JOIN range($n_boot) d(draw)
    CROSS JOIN LATERAL (SELECT unnest(range(m.n_objects)) AS slot) s
),
means AS (
    SELECT d.method, d.model_id, d.draw, sum(o.hits)::DOUBLE / sum(o.n) AS mean
    FROM draws d JOIN objects o USING (method, model_id, k)
    GROUP BY d.method, d.model_id, d.draw
),
intervals AS (
    SELECT method, model_id,
           quantile_cont(mean, 0.025) AS success_low,
           quantile_cont(mean, 0.975) AS success_high
    FROM means GROUP BY method, model_id
)
SELECT
    p.method,
    nullif(p.model_id, '') AS model_id,
    count(*) AS scenes,
    count(DISTINCT p.object_id) AS objects,
    avg(p.success::INT) AS success,
    any_value(i.success_low) AS success_low,
    any_value(i.success_high) AS success_high,
    avg(p.collision_free::INT) AS collision_free,
    avg(p.force_closure::INT) AS force_closure,
    count(*) FILTER (WHERE p.failure IN ('bad_cloud', 'no_pair')) AS n_no_pick,
    count(*) FILTER (WHERE p.failure = 'collision') AS n_collision,
    count(*) FILTER (WHERE p.failure IN ('no_contact', 'no_closure')) AS n_no_closure,
    count(*) FILTER (WHERE p.failure = 'slip') AS n_slip,
    count(*) FILTER (WHERE p.success) AS n_success,
    avg(p.score) AS mean_true_q,
    median(p.max_payload_kg) AS median_payload_kg
FROM picks p JOIN intervals i USING (method, model_id)
GROUP BY p.method, p.model_id
ORDER BY CASE p.method WHEN 'model' THEN 0 WHEN 'model_lift' THEN 1 WHEN 'analytic' THEN 2
    WHEN 'analytic_payload' THEN 3 WHEN 'analytic_lift' THEN 4 WHEN 'random' THEN 5
    WHEN 'oracle' THEN 6 WHEN 'oracle_payload' THEN 7 WHEN 'oracle_lift' THEN 8 ELSE 9 END,
    p.model_id;
