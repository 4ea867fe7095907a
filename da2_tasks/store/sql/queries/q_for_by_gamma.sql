-- Fig. 3a's curves summarised: per friction-cone γ (grasps.cone_tan), the objects with pairs,
-- the kept pairs, and the mean and quartiles of Q_for = 1 − ω.
SELECT
    g.cone_tan,
    count(DISTINCT p.object_id) AS n_objects,
    count(*) AS n_pairs,
    avg(1.0 - p.omega) AS mean_q_for,
    quantile_cont(1.0 - p.omega, 0.25) AS q25_q_for,
    quantile_cont(1.0 - p.omega, 0.5) AS median_q_for,
    quantile_cont(1.0 - p.omega, 0.75) AS q75_q_for
FROM pairs p
JOIN grasps g ON g.object_id = p.object_id AND g.grasp_id = p.grasp_a
GROUP BY g.cone_tan
ORDER BY g.cone_tan;
