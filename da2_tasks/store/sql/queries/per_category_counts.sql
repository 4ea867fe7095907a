-- Per object category: objects (ok / rejected), single grasps, kept pairs, pairs per object,
-- the mean combined score and the pairs in each class (pair_scores.label).
-- (object_grasp_counts, object_pair_counts: views_stats.sql)
WITH grasp_counts AS (SELECT object_id, n_grasps FROM object_grasp_counts),
pair_counts AS (
    SELECT object_id, n_pairs, sum_score, n_bad, n_medium, n_good FROM object_pair_counts
)
SELECT
    o.category,
    count(*) AS n_objects,
    count(*) FILTER (WHERE o.status = 'ok') AS n_ok,
    count(*) FILTER (WHERE o.status = 'rejected') AS n_rejected,
    CAST(coalesce(sum(g.n_grasps), 0) AS BIGINT) AS n_grasps,
    CAST(coalesce(sum(p.n_pairs), 0) AS BIGINT) AS n_pairs,
    coalesce(sum(p.n_pairs), 0) / nullif(count(*) FILTER (WHERE o.status = 'ok'), 0)
        AS pairs_per_object,
    sum(p.sum_score) / nullif(sum(p.n_pairs), 0) AS mean_score,
    CAST(coalesce(sum(p.n_bad), 0) AS BIGINT) AS n_bad,
    CAST(coalesce(sum(p.n_medium), 0) AS BIGINT) AS n_medium,
    CAST(coalesce(sum(p.n_good), 0) AS BIGINT) AS n_good
FROM objects o
LEFT JOIN grasp_counts g USING (object_id)
LEFT JOIN pair_counts p USING (object_id)
GROUP BY o.category
ORDER BY n_pairs DESC, o.category;
