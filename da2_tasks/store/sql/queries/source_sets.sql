-- Where the meshes came from: one row per source set (objects.source_set: 'builtin' for the
-- embedded procedural set, a meshes folder's name, 'da2-h5' for imported files), with its objects,
-- categories and the range of applied scale factors.
SELECT
    source_set,
    count(*) AS n_objects,
    count(*) FILTER (WHERE status = 'ok') AS n_ok,
    count(*) FILTER (WHERE status = 'rejected') AS n_rejected,
    string_agg(DISTINCT category, ', ' ORDER BY category) AS categories,
    min(scale) AS min_scale,
    max(scale) AS max_scale
FROM objects
GROUP BY source_set
ORDER BY source_set;
