-- What the warehouse holds, for the dataset card: objects (ok / rejected), categories, single
-- grasps, kept pairs, pairs in each class, scenes, scene pairs (visible / usable) and pairs
-- imported from h5 files.
SELECT
    (SELECT count(*) FROM objects) AS n_objects,
    (SELECT count(*) FROM objects WHERE status = 'ok') AS n_ok,
    (SELECT count(*) FROM objects WHERE status = 'rejected') AS n_rejected,
    (SELECT count(DISTINCT category) FROM objects WHERE status = 'ok') AS n_categories,
    (SELECT count(*) FROM grasps) AS n_grasps,
    (SELECT count(*) FROM pairs) AS n_pairs,
    (SELECT CAST(coalesce(sum(n_bad), 0) AS BIGINT) FROM object_pair_counts) AS n_bad,
    (SELECT CAST(coalesce(sum(n_medium), 0) AS BIGINT) FROM object_pair_counts) AS n_medium,
    (SELECT CAST(coalesce(sum(n_good), 0) AS BIGINT) FROM object_pair_counts) AS n_good,
    (SELECT count(*) FROM scenes WHERE status = 'ok') AS n_scenes,
    (SELECT count(*) FROM scene_pairs) AS n_scene_pairs,
    (SELECT count(*) FROM scene_pairs WHERE visible) AS n_scene_pairs_visible,
    (SELECT count(*) FROM scene_pairs WHERE usable) AS n_scene_pairs_usable,
    (SELECT count(*) FROM imported_qualities) AS n_imported_pairs;
