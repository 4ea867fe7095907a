-- What a checkpoint must remember about its labels (docs/spec.md §8): the class thresholds and the σ_m
-- normaliser of Q_dex, both from the training split (score_reference_objects), and the preset.
SELECT
    any_value(threshold_preset) AS threshold_preset,
    any_value(threshold_medium) AS threshold_medium,
    any_value(threshold_good) AS threshold_good,
    (SELECT max_msv FROM score_normaliser) AS msv_max
FROM pair_scores;
