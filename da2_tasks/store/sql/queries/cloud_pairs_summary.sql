-- The cloud_pairs table per split (docs/learning.md, "cloud_pairs"; issue 20 item 3): rendered
-- scenes and those with candidates (a scene selection could not use has none), candidates per
-- scene, the share of true pairs (collision-free ∧ force closure on the mesh) and of good true
-- pairs (label 2), the simulated lifts per stratum and the share of them that lifted (stratum
-- 'random': an unbiased lift rate of the true pairs; 'payload': those of lowest certified peak
-- force), and the share of rows whose success is known. A warehouse without splits: 'all'.
WITH scene_split AS (
    SELECT sc.scene_id, coalesce(sp.split, 'all') AS split
    FROM scenes sc LEFT JOIN splits sp USING (object_id)
    WHERE sc.status = 'ok'
),
per_scene AS (
    SELECT scene_id, object_id, count(*) AS n_candidates,
           count(*) FILTER (WHERE collision_free AND force_closure) AS n_true,
           count(*) FILTER (WHERE collision_free AND force_closure AND label = 2) AS n_good,
           count(lifted) FILTER (WHERE lift_stratum = 'random') AS n_lifts_random,
           count(*) FILTER (WHERE lift_stratum = 'random' AND lifted) AS n_lifted_random,
           count(lifted) FILTER (WHERE lift_stratum = 'payload') AS n_lifts_payload,
           count(*) FILTER (WHERE lift_stratum = 'payload' AND lifted) AS n_lifted_payload,
           count(success) AS n_known,
           count(*) FILTER (WHERE success) AS n_success
    FROM cloud_pairs
    GROUP BY scene_id, object_id
)
SELECT
    s.split,
    count(*) AS scenes,
    count(p.scene_id) AS scenes_with_candidates,
    count(DISTINCT p.object_id) AS objects,
    coalesce(sum(p.n_candidates), 0)::BIGINT AS candidates,
    min(p.n_candidates) AS candidates_min,
    median(p.n_candidates) AS candidates_median,
    max(p.n_candidates) AS candidates_max,
    sum(p.n_true)::DOUBLE / sum(p.n_candidates) AS true_share,
    sum(p.n_good)::DOUBLE / sum(p.n_candidates) AS good_share,
    coalesce(sum(p.n_lifts_random + p.n_lifts_payload), 0)::BIGINT AS lifts,
    sum(p.n_lifted_random + p.n_lifted_payload)::DOUBLE
        / nullif(sum(p.n_lifts_random + p.n_lifts_payload), 0) AS lifted_share,
    coalesce(sum(p.n_lifts_random), 0)::BIGINT AS lifts_random,
    sum(p.n_lifted_random)::DOUBLE / nullif(sum(p.n_lifts_random), 0) AS lifted_share_random,
    coalesce(sum(p.n_lifts_payload), 0)::BIGINT AS lifts_payload,
    sum(p.n_lifted_payload)::DOUBLE / nullif(sum(p.n_lifts_payload), 0) AS lifted_share_payload,
    sum(p.n_known)::DOUBLE / sum(p.n_candidates) AS success_known_share,
    coalesce(sum(p.n_success), 0)::BIGINT AS successes
FROM scene_split s LEFT JOIN per_scene p USING (scene_id)
GROUP BY s.split
ORDER BY CASE s.split WHEN 'train' THEN 0 WHEN 'val' THEN 1 WHEN 'test' THEN 2 ELSE 3 END;
