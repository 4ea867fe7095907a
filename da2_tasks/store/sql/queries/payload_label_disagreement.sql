-- The pairs where the paper's label and the force-optimised payload disagree most: 'good'
-- pairs (label 2) holding the least, and 'bad' pairs (label 0) holding the most, $n of each,
-- with what `da2 show pair` needs to draw them (object_id, pair_id). Ties (equal payload and
-- score) are broken by (object_id, pair_id), so the same warehouse gives the same rows.
-- For $n ≤ 1000 (DISAGREEMENT_RANKED: the cap of payload_disagreement_ranked, views_stats.sql)
-- the first $n of the ranked view; above it two top-n's over every pair. The literal lets
-- DuckDB drop the branch not taken when it plans the statement, so only one is read.
-- (d NOT MATERIALIZED: read twice, DuckDB would otherwise copy all 20 M rows of its 9 columns
-- before the two top-n.)
WITH ranked AS (
    SELECT disagreement, object_id, pair_id, label, score, omega, msv, cos_theta_g,
           max_payload_kg, payload_ok
    FROM payload_disagreement_ranked
    WHERE $n <= 1000 AND rank <= $n
),
d AS NOT MATERIALIZED (  -- pair_payload: views_stats.sql
    SELECT object_id, pair_id, label, score, omega, msv, cos_theta_g, max_payload_kg, payload_ok
    FROM pair_payload
    WHERE $n > 1000
),
good_but_weak AS (
    SELECT 'good label, low payload' AS disagreement, *
    FROM d WHERE label = 2
    ORDER BY max_payload_kg ASC, score DESC, object_id, pair_id LIMIT $n
),
bad_but_strong AS (
    SELECT 'bad label, high payload' AS disagreement, *
    FROM d WHERE label = 0
    ORDER BY max_payload_kg DESC, score ASC, object_id, pair_id LIMIT $n
)
SELECT * FROM ranked
UNION ALL
SELECT * FROM good_but_weak
UNION ALL
SELECT * FROM bad_but_strong
ORDER BY disagreement, max_payload_kg DESC, score, object_id, pair_id;
