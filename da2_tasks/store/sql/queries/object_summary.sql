-- One row per object: name, category, status, single grasps, kept pairs, mean / best combined
-- score and good pairs; most pairs first (the report draws the first object's picture).
-- (object_grasp_counts, object_pair_counts: views_stats.sql)
WITH grasp_counts AS (SELECT object_id, n_grasps FROM object_grasp_counts),
pair_counts AS (SELECT object_id, n_pairs, mean_score, max_score, n_good FROM object_pair_counts)
SELECT
    o.object_id,
    o.source_name,
    o.category,
    o.status,
    coalesce(g.n_grasps, 0) AS n_grasps,
    coalesce(p.n_pairs, 0) AS n_pairs,
    p.mean_score,
    p.max_score,
    coalesce(p.n_good, 0) AS n_good
FROM objects o
LEFT JOIN grasp_counts g USING (object_id)
LEFT JOIN pair_counts p USING (object_id)
ORDER BY n_pairs DESC, o.object_id;
