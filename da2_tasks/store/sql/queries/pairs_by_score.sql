-- Fig. 3b: number of kept pairs against the combined score Q = α Q_for + β Q_dex + γ_w Q_tor
-- (pair_scores), $bins equal bins over [0, 1]; empty bins are listed with 0. The class
-- thresholds to mark come from class_balance.sql.
WITH bins AS (SELECT range AS bin FROM range(0, $bins)),
counts AS (
    SELECT least(CAST(floor(score * $bins) AS BIGINT), $bins - 1) AS bin, count(*) AS n_pairs
    FROM pair_scores
    WHERE score IS NOT NULL
    GROUP BY ALL
)
SELECT
    b.bin,
    b.bin / $bins AS score_lo,
    (b.bin + 1) / $bins AS score_hi,
    coalesce(c.n_pairs, 0) AS n_pairs
FROM bins b
LEFT JOIN counts c USING (bin)
ORDER BY b.bin;
