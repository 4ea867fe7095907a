-- Simulated lift success rate by ω-tercile, by the paper's class label and by payload_ok
-- (one row per (grouping, value)): the lifts of `da2 lift` joined to pair_scores and
-- pair_physics. rise and slip are medians [m].
WITH d AS (SELECT tercile, label, payload_ok, success, rise_m, slip_m FROM lift_facts),
long AS (
    SELECT 'tercile' AS grouping, CAST(tercile AS VARCHAR) AS value, success, rise_m, slip_m FROM d
    UNION ALL SELECT 'label', CAST(label AS VARCHAR), success, rise_m, slip_m FROM d
    UNION ALL SELECT 'payload_ok', CAST(payload_ok AS VARCHAR), success, rise_m, slip_m FROM d
)
SELECT
    grouping,
    value,
    count(*) AS n_lifts,
    avg(CAST(success AS INTEGER)) AS success_rate,
    median(rise_m) AS rise_m_median,
    median(slip_m) AS slip_m_median
FROM long
GROUP BY grouping, value
ORDER BY grouping, value;
