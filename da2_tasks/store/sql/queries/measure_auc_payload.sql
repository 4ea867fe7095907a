-- ROC AUC of each paper measure for payload_ok (the Mann–Whitney statistic: the probability
-- that a random pair holding the payload scores higher than a random pair that does not, ties
-- counted half). Measures are oriented higher = better: q_for = 1 − ω, msv = σ_m,
-- q_tor = cos θ_G, score = Q. NULL when all pairs share one payload_ok value.
WITH d AS (
    SELECT s.q_for, s.msv, s.q_tor, s.score, x.payload_ok
    FROM pair_scores s
    JOIN pair_physics x USING (object_id, pair_id)
),
long AS (
    SELECT 'q_for' AS measure, q_for AS value, payload_ok FROM d
    UNION ALL SELECT 'msv', msv, payload_ok FROM d
    UNION ALL SELECT 'q_tor', q_tor, payload_ok FROM d
    UNION ALL SELECT 'score', score, payload_ok FROM d
),
ranked AS (
    SELECT
        measure,
        payload_ok,
        -- the mid-rank of a group of ties: (first rank + last rank) / 2
        rank() OVER (PARTITION BY measure ORDER BY value)
            + (count(*) OVER (PARTITION BY measure, value) - 1) / 2.0 AS mid_rank
    FROM long
),
sums AS (
    SELECT
        measure,
        count(*) FILTER (WHERE payload_ok) AS n_pos,
        count(*) FILTER (WHERE NOT payload_ok) AS n_neg,
        sum(mid_rank) FILTER (WHERE payload_ok) AS rank_sum_pos
    FROM ranked
    GROUP BY measure
)
SELECT
    measure,
    n_pos,
    n_neg,
    CASE WHEN n_pos > 0 AND n_neg > 0
         THEN (rank_sum_pos - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg)
    END AS auc
FROM sums
ORDER BY CASE measure WHEN 'q_for' THEN 0 WHEN 'msv' THEN 1 WHEN 'q_tor' THEN 2 ELSE 3 END;
