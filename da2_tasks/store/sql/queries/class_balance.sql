-- Class balance (bad 0 / medium 1 / good 2) under both threshold presets (docs/spec.md §5):
-- 'balanced' = the terciles of Q over the reference objects (as pair_scores computes them),
-- 'paper' = ($paper_medium, $paper_good) = (0.85, 0.92). `active` marks the preset the
-- warehouse's pair_scores.label uses. Every (preset, label) is listed, empty ones with 0.
WITH reference AS (
    SELECT s.score FROM pair_scores s SEMI JOIN score_reference_objects r USING (object_id)
),
presets AS (
    SELECT 'balanced' AS preset,
           (SELECT quantile_cont(score, 1.0 / 3) FROM reference) AS threshold_medium,
           (SELECT quantile_cont(score, 2.0 / 3) FROM reference) AS threshold_good
    UNION ALL
    SELECT 'paper', CAST($paper_medium AS DOUBLE), CAST($paper_good AS DOUBLE)
),
labelled AS (
    SELECT p.preset,
           CASE WHEN s.score >= p.threshold_good THEN 2
                WHEN s.score >= p.threshold_medium THEN 1
                ELSE 0 END AS label
    FROM pair_scores s CROSS JOIN presets p
    WHERE s.score IS NOT NULL
),
counts AS (SELECT preset, label, count(*) AS n_pairs FROM labelled GROUP BY ALL),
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
