-- GENERATED from da2_tasks.config.ScoreConfig by
-- `python -m da2_tasks.store.score_defaults`;
-- do not edit (tests/test_score_defaults.py checks it). The score settings a warehouse
-- with no run falls back on (views_scores.sql: score_settings).
CREATE OR REPLACE VIEW score_defaults AS
SELECT
    0.4::DOUBLE AS alpha,
    0.5::DOUBLE AS beta,
    0.1::DOUBLE AS gamma_w,
    'balanced' AS thresholds,
    0.85::DOUBLE AS paper_threshold_medium,
    0.92::DOUBLE AS paper_threshold_good;
