-- Normalised measures, combined score and classes (docs/spec.md §5, paper §IV-C).
-- In SQL because Q_dex needs a dataset-wide maximum. Loaded after the per-table views (store/warehouse.py: one view per schema).

-- The score settings of the latest run (its RunConfig.score), or ScoreConfig's defaults on an
-- empty warehouse (score_defaults: generated from ScoreConfig, views_0_score_defaults.sql): alpha, beta, gamma_w weight Q_for, Q_dex, Q_tor; thresholds is the class
-- preset; paper_medium, paper_good are the 'paper' preset's thresholds.
CREATE OR REPLACE VIEW score_settings AS
WITH latest AS (
    SELECT config_json FROM runs ORDER BY finished_at DESC LIMIT 1
)
SELECT
    coalesce((SELECT json_extract(config_json, '$.score.alpha')::DOUBLE FROM latest), (SELECT alpha FROM score_defaults)) AS alpha,
    coalesce((SELECT json_extract(config_json, '$.score.beta')::DOUBLE FROM latest), (SELECT beta FROM score_defaults)) AS beta,
    coalesce((SELECT json_extract(config_json, '$.score.gamma_w')::DOUBLE FROM latest), (SELECT gamma_w FROM score_defaults)) AS gamma_w,
    coalesce((SELECT json_extract_string(config_json, '$.score.thresholds') FROM latest), (SELECT thresholds FROM score_defaults)) AS thresholds,
    coalesce((SELECT json_extract(config_json, '$.score.paper_threshold_medium')::DOUBLE FROM latest), (SELECT paper_threshold_medium FROM score_defaults)) AS paper_medium,
    coalesce((SELECT json_extract(config_json, '$.score.paper_threshold_good')::DOUBLE FROM latest), (SELECT paper_threshold_good FROM score_defaults)) AS paper_good;

-- The objects whose pairs define the normalisation and the balanced thresholds: the training
-- split (split set 'default') once the splits table has rows; until then every 'ok' object.
-- Thresholds and max σ_m from the training split only, so val/test labels leak nothing.
CREATE OR REPLACE VIEW score_reference_objects AS
SELECT object_id FROM objects
WHERE status = 'ok'
  AND (
    NOT EXISTS (SELECT 1 FROM splits WHERE split_set = 'default')
    OR object_id IN (
        SELECT object_id FROM splits WHERE split_set = 'default' AND split = 'train'
    )
  );

-- The σ_m normaliser of Q_dex: the largest σ_m over the reference pairs (one row).
CREATE OR REPLACE VIEW score_normaliser AS
SELECT max(p.msv) AS max_msv FROM pairs p SEMI JOIN score_reference_objects r USING (object_id);

-- Every pair with its normalised measures and combined score Q (pair_scores before the
-- classes: the balanced thresholds below are quantiles of this score).
CREATE OR REPLACE VIEW pair_combined_scores AS
WITH settings AS (SELECT * FROM score_settings),
scored AS (
    SELECT
        p.*,
        1.0 - p.omega AS q_for,
        p.msv / nullif(n.max_msv, 0) AS q_dex,
        p.cos_theta_g AS q_tor
    FROM pairs p CROSS JOIN score_normaliser n
)
SELECT scored.*, s.alpha * q_for + s.beta * q_dex + s.gamma_w * q_tor AS score
FROM scored CROSS JOIN settings s;

-- Balanced thresholds: the terciles of Q over the reference pairs (the paper chose its
-- thresholds "to balance the number of grasps in each bin"); one row, NULLs without pairs.
CREATE OR REPLACE VIEW score_terciles AS
SELECT
    quantile_cont(c.score, 1.0 / 3) AS tercile_medium,
    quantile_cont(c.score, 2.0 / 3) AS tercile_good
FROM pair_combined_scores c SEMI JOIN score_reference_objects r USING (object_id);

-- The classes: thresholds of the run's preset, balanced (score_terciles) or paper's
-- (paper_medium, paper_good).
CREATE OR REPLACE VIEW pair_scores AS
WITH thresholds AS (
    SELECT
        s.thresholds AS threshold_preset,
        CASE WHEN s.thresholds = 'paper' THEN s.paper_medium
             ELSE (SELECT tercile_medium FROM score_terciles) END AS threshold_medium,
        CASE WHEN s.thresholds = 'paper' THEN s.paper_good
             ELSE (SELECT tercile_good FROM score_terciles) END AS threshold_good
    FROM score_settings s
)
SELECT
    combined.*,
    CAST(CASE WHEN score >= t.threshold_good THEN 2
              WHEN score >= t.threshold_medium THEN 1
              ELSE 0 END AS TINYINT) AS label,
    t.threshold_preset,
    t.threshold_medium,
    t.threshold_good
FROM pair_combined_scores combined CROSS JOIN thresholds t;
