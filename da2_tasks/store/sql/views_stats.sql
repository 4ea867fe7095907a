-- Derived data the committed queries (sql/queries/*.sql) read: per-object and per-group
-- aggregates, the joins the figures need, and the full-scan statistics without parameters.
-- Each view is exact over the current rows. A compaction materialises them
-- (store/compact.py, MATERIALISED): while none of a view's tables changed since, the view
-- reads its stored rows, so a query over 20 M pairs reads thousands of rows, not millions.

-- Per object: its pairs (count, score sum / mean / max, pairs in each class) and grasps.
CREATE OR REPLACE VIEW object_pair_counts AS
SELECT
    object_id,
    count(*) AS n_pairs,
    sum(score) AS sum_score,
    avg(score) AS mean_score,
    max(score) AS max_score,
    count(*) FILTER (WHERE label = 0) AS n_bad,
    count(*) FILTER (WHERE label = 1) AS n_medium,
    count(*) FILTER (WHERE label = 2) AS n_good
FROM pair_scores
GROUP BY object_id;

CREATE OR REPLACE VIEW object_grasp_counts AS
SELECT object_id, count(*) AS n_grasps FROM grasps GROUP BY object_id;

-- Per object: its pairs' count and the ends of their sorted ω and σ_m (min and max; DuckDB
-- orders NaN last, as numpy's sort does): an imported file's pairs can only equal an object's
-- within a tolerance where these do (objects_with_pair_count reads the candidates only).
CREATE OR REPLACE VIEW object_pair_fingerprints AS
SELECT
    object_id,
    count(*) AS n_pairs,
    min(omega) AS omega_min,
    max(omega) AS omega_max,
    min(msv) AS msv_min,
    max(msv) AS msv_max
FROM pairs
GROUP BY object_id;

-- The four dexterity measures of every kept pair, and nothing else: materialised, a scan of
-- all four reads 20 M × 4 doubles, not the wide pairs files.
CREATE OR REPLACE VIEW pair_measures AS
SELECT omega, msv, lambda_min, cos_theta_g FROM pairs;

-- The dexterity measures, one row per (measure, pair): λ_min as is and as log10 (positive
-- values only, for the histogram).
CREATE OR REPLACE VIEW pair_measure_values AS
SELECT 'omega' AS measure, omega AS value FROM pair_measures
UNION ALL SELECT 'msv', msv FROM pair_measures
UNION ALL SELECT 'lambda_min', lambda_min FROM pair_measures
UNION ALL SELECT 'log10_lambda_min', log10(lambda_min) FROM pair_measures WHERE lambda_min > 0
UNION ALL SELECT 'cos_theta_g', cos_theta_g FROM pair_measures;

-- Per measure: count, min, quantiles, max, mean (measure_summary, measure_histograms' ranges).
CREATE OR REPLACE VIEW pair_measure_stats AS
SELECT
    measure,
    count(*) AS n_rows,
    count(value) AS n,
    min(value) AS min,
    quantile_cont(value, 0.05) AS p05,
    quantile_cont(value, 0.5) AS median,
    quantile_cont(value, 0.95) AS p95,
    max(value) AS max,
    avg(value) AS mean
FROM pair_measure_values
GROUP BY measure;

-- Q_for = 1 − ω of every pair with the friction-cone γ (grasps.cone_tan) of its grasp a.
CREATE OR REPLACE VIEW pair_gamma AS
SELECT p.object_id, 1.0 - p.omega AS q_for, g.cone_tan
FROM pairs p
JOIN grasps g ON g.object_id = p.object_id AND g.grasp_id = p.grasp_a;

-- Per γ: objects, pairs, mean and quartiles of Q_for (q_for_by_gamma).
CREATE OR REPLACE VIEW gamma_q_for_stats AS
SELECT
    cone_tan,
    count(DISTINCT object_id) AS n_objects,
    count(*) AS n_pairs,
    avg(q_for) AS mean_q_for,
    quantile_cont(q_for, 0.25) AS q25_q_for,
    quantile_cont(q_for, 0.5) AS median_q_for,
    quantile_cont(q_for, 0.75) AS q75_q_for
FROM pair_gamma
GROUP BY cone_tan;

-- Every pair with a force-optimised payload: its scores and classes next to the payload.
CREATE OR REPLACE VIEW pair_payload AS
SELECT
    s.object_id, s.pair_id, s.tercile, s.label, s.score, s.omega, s.msv, s.cos_theta_g,
    s.q_for, s.q_tor, x.feasible, x.payload_ok, x.max_payload_kg
FROM pair_scores s
JOIN pair_physics x USING (object_id, pair_id);

-- The pairs whose label and payload disagree most, ranked each way: 'good' pairs (label 2) by
-- least payload, 'bad' pairs (label 0) by most, ties broken by score then (object_id, pair_id).
-- Only the first 1000 of each (DISAGREEMENT_RANKED in payload_label_disagreement.sql, which reads
-- these for $n ≤ 1000 instead of two top-n's over every pair: 4 ms instead of ~0.5 s at 10 k
-- objects; the compaction materialises it).
CREATE OR REPLACE VIEW payload_disagreement_ranked AS
SELECT 'good label, low payload' AS disagreement,
       row_number() OVER (ORDER BY max_payload_kg ASC, score DESC, object_id, pair_id) AS rank, *
FROM (
    SELECT object_id, pair_id, label, score, omega, msv, cos_theta_g, max_payload_kg, payload_ok
    FROM pair_payload WHERE label = 2
    ORDER BY max_payload_kg ASC, score DESC, object_id, pair_id LIMIT 1000
)
UNION ALL
SELECT 'bad label, high payload' AS disagreement,
       row_number() OVER (ORDER BY max_payload_kg DESC, score ASC, object_id, pair_id) AS rank, *
FROM (
    SELECT object_id, pair_id, label, score, omega, msv, cos_theta_g, max_payload_kg, payload_ok
    FROM pair_payload WHERE label = 0
    ORDER BY max_payload_kg DESC, score ASC, object_id, pair_id LIMIT 1000
);

-- Per class label (payload_by_label) and per ω-tercile (payload_by_tercile): the share of
-- pairs holding the configured payload and the quartiles of max_payload_kg [kg].
CREATE OR REPLACE VIEW payload_label_stats AS
SELECT
    label,
    count(*) AS n_pairs,
    avg(CAST(feasible AS INTEGER)) AS share_feasible,
    avg(CAST(payload_ok AS INTEGER)) AS share_payload_ok,
    quantile_cont(max_payload_kg, 0.25) AS max_payload_kg_q1,
    quantile_cont(max_payload_kg, 0.5) AS max_payload_kg_median,
    quantile_cont(max_payload_kg, 0.75) AS max_payload_kg_q3
FROM pair_payload
GROUP BY label;

CREATE OR REPLACE VIEW payload_tercile_stats AS
SELECT
    tercile,
    count(*) AS n_pairs,
    avg(CAST(feasible AS INTEGER)) AS share_feasible,
    avg(CAST(payload_ok AS INTEGER)) AS share_payload_ok,
    quantile_cont(max_payload_kg, 0.25) AS max_payload_kg_q1,
    quantile_cont(max_payload_kg, 0.5) AS max_payload_kg_median,
    quantile_cont(max_payload_kg, 0.75) AS max_payload_kg_q3
FROM pair_payload
GROUP BY tercile;

-- ROC AUC of each paper measure for payload_ok (measure_auc_payload: the Mann–Whitney
-- statistic, ties counted half; measures oriented higher = better). The mid-rank of a group
-- of ties is (first rank + last rank) / 2; one window per measure (a window partitioned by
-- the measure's name sorts all four in one partition, several times slower).
CREATE OR REPLACE VIEW payload_measure_auc AS
WITH ranked AS (
    SELECT 'q_for' AS measure, payload_ok,
           rank() OVER (ORDER BY q_for) + (count(*) OVER (PARTITION BY q_for) - 1) / 2.0 AS mid_rank
    FROM pair_payload
    UNION ALL
    SELECT 'msv', payload_ok,
           rank() OVER (ORDER BY msv) + (count(*) OVER (PARTITION BY msv) - 1) / 2.0 AS mid_rank
    FROM pair_payload
    UNION ALL
    SELECT 'q_tor', payload_ok,
           rank() OVER (ORDER BY q_tor) + (count(*) OVER (PARTITION BY q_tor) - 1) / 2.0 AS mid_rank
    FROM pair_payload
    UNION ALL
    SELECT 'score', payload_ok,
           rank() OVER (ORDER BY score) + (count(*) OVER (PARTITION BY score) - 1) / 2.0 AS mid_rank
    FROM pair_payload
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
FROM sums;

-- Every simulated lift (pair_lifts) with its pair's scores, class and payload.
CREATE OR REPLACE VIEW lift_facts AS
SELECT
    s.object_id, s.pair_id, s.tercile, s.label, s.q_for, s.msv, s.q_tor, s.score,
    x.payload_ok, x.max_payload_kg, l.success, l.rise_m,
    greatest(l.slip_a_m, l.slip_b_m) AS slip_m
FROM pair_lifts l
JOIN pair_scores s USING (object_id, pair_id)
JOIN pair_physics x USING (object_id, pair_id);

-- Scene pairs with a reach label, counted per (setup, category, usable, reachable, class).
-- (The scene pairs are joined to their reach rows first: a plan that joins scene_pairs to
-- pair_scores on pair_id alone makes a row per (scene pair, object).)
CREATE OR REPLACE VIEW reach_counts AS
WITH reach AS MATERIALIZED (
    SELECT r.object_id, r.pair_id, r.setup, r.reachable, sp.usable
    FROM scene_reach r
    JOIN scene_pairs sp ON sp.scene_id = r.scene_id AND sp.pair_id = r.pair_id
)
SELECT x.setup, o.category, x.usable, x.reachable, s.label, count(*) AS n_pairs
FROM reach x
JOIN pair_scores s ON s.object_id = x.object_id AND s.pair_id = x.pair_id
JOIN objects o ON o.object_id = x.object_id
GROUP BY ALL;

-- Per (model, split): predictions counted by (true class, predicted class = arg max p).
CREATE OR REPLACE VIEW prediction_confusion AS
SELECT
    pr.model_id,
    pr.split,
    ps.label AS truth,
    CASE WHEN pr.p_good >= pr.p_medium AND pr.p_good >= pr.p_bad THEN 2
         WHEN pr.p_medium >= pr.p_bad THEN 1
         ELSE 0 END AS predicted,
    count(*) AS n_pairs
FROM predictions pr
JOIN pair_scores ps USING (object_id, pair_id)
GROUP BY ALL;

-- Per (model, split, ranking method, scene): the learning_ranking metrics that do not depend
-- on k, and the ranks of the truly "good" pairs (top-k precision for any k). Methods: 'model'
-- ranks by P(good), 'random' by the seeded tie_break alone, 'oracle' by the true Q,
-- 'analytic-cloud' by that reference's P(good); ties broken by tie_break, never by pair_id.
CREATE OR REPLACE VIEW prediction_rankings AS
WITH base AS (
    SELECT pr.model_id, pr.split, pr.scene_id, pr.object_id, pr.pair_id, pr.p_good,
           pr.tie_break, ps.label, ps.score
    FROM predictions pr
    JOIN pair_scores ps USING (object_id, pair_id)
),
analytic AS (
    SELECT b.model_id, b.split, b.scene_id, b.object_id, b.pair_id, a.p_good, b.tie_break,
           b.label, b.score
    FROM base b
    JOIN predictions a
      ON a.model_id = 'analytic-cloud' AND a.scene_id = b.scene_id AND a.pair_id = b.pair_id
),
scored AS (
    SELECT model_id, split, 'model' AS method, scene_id, object_id, label, score,
           p_good AS key, tie_break FROM base
    UNION ALL
    SELECT model_id, split, 'random', scene_id, object_id, label, score, 0.0, tie_break
    FROM base
    UNION ALL
    SELECT model_id, split, 'oracle', scene_id, object_id, label, score, score, tie_break
    FROM base
    UNION ALL
    SELECT model_id, split, 'analytic-cloud', scene_id, object_id, label, score, p_good,
           tie_break FROM analytic
),
ranked AS (
    SELECT
        *,
        row_number() OVER (
            PARTITION BY model_id, split, method, scene_id ORDER BY key DESC, tie_break
        ) AS rank,
        row_number() OVER (
            PARTITION BY model_id, split, method, scene_id ORDER BY score DESC, tie_break
        ) AS q_rank
    FROM scored
)
SELECT
    model_id,
    split,
    method,
    scene_id,
    any_value(object_id) AS object_id,
    count(*) AS n_pairs,
    avg(CAST(label = 2 AS DOUBLE)) AS good_fraction,
    max(CAST(label = 2 AS DOUBLE)) FILTER (WHERE rank = 1) AS top1_good,
    max(score) - max(score) FILTER (WHERE rank = 1) AS regret_at_1,
    corr(CAST(rank AS DOUBLE), CAST(q_rank AS DOUBLE)) AS spearman,
    list(rank ORDER BY rank) FILTER (WHERE label = 2) AS good_ranks
FROM ranked
GROUP BY model_id, split, method, scene_id;
