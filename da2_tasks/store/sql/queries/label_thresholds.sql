-- The class thresholds of pair_scores (docs/spec.md §5): the preset ('balanced' or 'paper') and the two
-- score thresholds (medium, good); NULL thresholds when the warehouse has no pairs.
SELECT
    s.thresholds AS threshold_preset,
    (SELECT any_value(threshold_medium) FROM pair_scores) AS threshold_medium,
    (SELECT any_value(threshold_good) FROM pair_scores) AS threshold_good
FROM score_settings s;
