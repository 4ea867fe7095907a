-- One row per object: name, category, status, single grasps, kept pairs, mean / best combined
-- score and good pairs; most pairs first (the report draws the first object's picture).
WITH grasp_counts AS (
    SELECT object_id, count(*) AS n_grasps FROM grasps GROUP BY object_id
),
pair_counts AS (
    SELECT object_id, count(*) AS n_pairs, avg(score) AS mean_score, max(score) AS max_score,
           count(*) FILTER (WHERE label = 2) AS n_good
    FROM pair_scores
    GROUP BY object_id
)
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
