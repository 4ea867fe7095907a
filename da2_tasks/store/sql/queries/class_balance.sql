-- Class balance (bad 0 / medium 1 / good 2) under both threshold presets (docs/spec.md §5):
-- 'balanced' = the terciles of Q over the reference objects (as pair_scores computes them),
-- 'paper' = ($paper_medium, $paper_good) = (0.85, 0.92). `active` marks the preset the
-- warehouse's pair_scores.label uses. Every (preset, label) is listed, empty ones with 0.
WITH presets AS (
    SELECT 'balanced' AS preset,
           (SELECT tercile_medium FROM score_terciles) AS threshold_medium,
           (SELECT tercile_good FROM score_terciles) AS threshold_good
    UNION ALL
    SELECT 'paper', CAST($paper_medium AS DOUBLE), CAST($paper_good AS DOUBLE)
),
t AS (
    SELECT
        any_value(threshold_medium) FILTER (WHERE preset = 'balanced') AS b_medium,
        any_value(threshold_good) FILTER (WHERE preset = 'balanced') AS b_good,
        any_value(threshold_medium) FILTER (WHERE preset = 'paper') AS p_medium,
        any_value(threshold_good) FILTER (WHERE preset = 'paper') AS p_good
    FROM presets
),
-- one pass over the scores for both presets: label 2 = score ≥ good, 1 = not 2 and
-- score ≥ medium, 0 = the rest (a NULL threshold never matches)
tally AS (
    SELECT
        count(*) AS n,
        count(*) FILTER (WHERE s.score >= t.b_good) AS b2,
        count(*) FILTER (WHERE (s.score >= t.b_good) IS NOT TRUE AND s.score >= t.b_medium) AS b1,
        count(*) FILTER (WHERE s.score >= t.p_good) AS p2,
        count(*) FILTER (WHERE (s.score >= t.p_good) IS NOT TRUE AND s.score >= t.p_medium) AS p1
    FROM pair_scores s CROSS JOIN t
    WHERE s.score IS NOT NULL
),
counts AS (
    SELECT preset, label, n_pairs
    FROM tally, LATERAL (
        VALUES ('balanced', 0, n - b2 - b1), ('balanced', 1, b1), ('balanced', 2, b2),
               ('paper', 0, n - p2 - p1), ('paper', 1, p1), ('paper', 2, p2)
    ) v(preset, label, n_pairs)
    WHERE n_pairs > 0
),
labels AS (SELECT range AS label FROM range(0, 3))
SELECT
    p.preset,
    p.preset = (SELECT thresholds FROM score_settings) AS active,
    p.threshold_medium,
    p.threshold_good,
    l.label,
    ['bad', 'medium', 'good'][l.label + 1] AS label_name,
    coalesce(c.n_pairs, 0) AS n_pairs,
    coalesce(c.n_pairs, 0) / nullif(sum(coalesce(c.n_pairs, 0)) OVER (PARTITION BY p.preset), 0)
        AS fraction
FROM presets p
CROSS JOIN labels l
LEFT JOIN counts c ON c.preset = p.preset AND c.label = l.label
ORDER BY p.preset, l.label;
