-- Fig. 3a: number of kept pairs against Q_for = 1 − ω, one curve per friction-cone γ
-- (grasps.cone_tan of the pair's grasps). $bins equal bins over Q_for ∈ [0, 1]; empty bins are
-- listed with 0. A γ-sweep runs this on each sweep warehouse and overlays the curves.
-- (pair_gamma: views_stats.sql)
WITH bins AS (SELECT range AS bin FROM range(0, $bins)),
counts AS (
    SELECT cone_tan,
           least(CAST(floor(q_for * $bins) AS BIGINT), $bins - 1) AS bin,
           count(*) AS n_pairs
    FROM pair_gamma
    GROUP BY ALL
),
gammas AS (SELECT DISTINCT cone_tan FROM counts)
SELECT
    g.cone_tan,
    b.bin,
    b.bin / $bins AS q_for_lo,
    (b.bin + 1) / $bins AS q_for_hi,
    coalesce(c.n_pairs, 0) AS n_pairs
FROM gammas g
CROSS JOIN bins b
LEFT JOIN counts c ON c.cone_tan = g.cone_tan AND c.bin = b.bin
ORDER BY g.cone_tan, b.bin;
