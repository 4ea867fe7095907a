-- The paper's Table I row for the data in this warehouse: pairs per object (the paper's
-- "grasps/obj.", up to 2001), objects, total pairs ("total grasps"), and how many kinds of label
-- each pair carries (dexterity measures; classes). The row's descriptive cells (6-DOF, Sim.,
-- Dual) describe the method, not the data; the report adds them.
-- (object_pair_counts, pair_measure_stats, object_pair_counts: views_stats.sql)
WITH per_object AS (SELECT object_id, n_pairs FROM object_pair_counts),
kinds AS (
    SELECT
        CAST(coalesce(any_value(n) FILTER (WHERE measure = 'omega'), 0) > 0 AS INTEGER)
        + CAST(coalesce(any_value(n) FILTER (WHERE measure = 'msv'), 0) > 0 AS INTEGER)
        + CAST(coalesce(any_value(n) FILTER (WHERE measure = 'cos_theta_g'), 0) > 0 AS INTEGER)
            AS n_measure_kinds
    FROM pair_measure_stats
)
SELECT
    (SELECT coalesce(max(n_pairs), 0) FROM per_object) AS max_pairs_per_object,
    (SELECT coalesce(avg(n_pairs), 0) FROM per_object) AS mean_pairs_per_object,
    (SELECT count(*) FROM objects WHERE status = 'ok') AS n_objects,
    (SELECT count(*) FROM per_object) AS n_objects_with_pairs,
    (SELECT count(*) FROM pairs) AS n_pairs,
    (SELECT count(*) FROM grasps) AS n_grasps,
    (SELECT n_measure_kinds FROM kinds) AS n_measure_kinds,
    (SELECT CAST(coalesce(sum(n_bad), 0) > 0 AS BIGINT) + CAST(coalesce(sum(n_medium), 0) > 0 AS BIGINT)
            + CAST(coalesce(sum(n_good), 0) > 0 AS BIGINT) FROM object_pair_counts)
        AS n_label_classes;
