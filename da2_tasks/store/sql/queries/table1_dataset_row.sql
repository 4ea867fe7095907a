-- The paper's Table I row for the data in this warehouse: pairs per object (the paper's
-- "grasps/obj.", up to 2001), objects, total pairs ("total grasps"), and how many kinds of label
-- each pair carries (dexterity measures; classes). The row's descriptive cells (6-DOF, Sim.,
-- Dual) describe the method, not the data; the report adds them.
WITH per_object AS (
    SELECT object_id, count(*) AS n_pairs FROM pairs GROUP BY object_id
)
SELECT
    (SELECT coalesce(max(n_pairs), 0) FROM per_object) AS max_pairs_per_object,
    (SELECT coalesce(avg(n_pairs), 0) FROM per_object) AS mean_pairs_per_object,
    (SELECT count(*) FROM objects WHERE status = 'ok') AS n_objects,
    (SELECT count(*) FROM per_object) AS n_objects_with_pairs,
    (SELECT count(*) FROM pairs) AS n_pairs,
    (SELECT count(*) FROM grasps) AS n_grasps,
    (SELECT CAST(count(omega) > 0 AS INTEGER) + CAST(count(msv) > 0 AS INTEGER)
            + CAST(count(cos_theta_g) > 0 AS INTEGER) FROM pairs) AS n_measure_kinds,
    (SELECT count(DISTINCT label) FROM pair_scores) AS n_label_classes;
