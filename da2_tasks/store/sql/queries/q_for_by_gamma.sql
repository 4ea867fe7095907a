-- Fig. 3a's curves summarised: per friction-cone γ (grasps.cone_tan), the objects with pairs,
-- the kept pairs, and the mean and quartiles of Q_for = 1 − ω.
SELECT cone_tan, n_objects, n_pairs, mean_q_for, q25_q_for, median_q_for, q75_q_for
FROM gamma_q_for_stats  -- views_stats.sql
ORDER BY cone_tan;
