-- The pairs where the paper's label and the force-optimised payload disagree most: 'good'
-- pairs (label 2) holding the least, and 'bad' pairs (label 0) holding the most, $n of each,
-- with what `da2 show pair` needs to draw them (object_id, pair_id).
-- (d NOT MATERIALIZED: read twice, DuckDB would otherwise copy all 20 M rows of its 9 columns
-- before the two top-n; 0.70 → 0.48 s at 10 k objects, the same rows.)
WITH d AS NOT MATERIALIZED (  -- pair_payload: views_stats.sql
    SELECT object_id, pair_id, label, score, omega, msv, cos_theta_g, max_payload_kg, payload_ok
    FROM pair_payload
),
good_but_weak AS (
    SELECT 'good label, low payload' AS disagreement, *
    FROM d WHERE label = 2 ORDER BY max_payload_kg ASC, score DESC LIMIT $n
),
bad_but_strong AS (
    SELECT 'bad label, high payload' AS disagreement, *
    FROM d WHERE label = 0 ORDER BY max_payload_kg DESC, score ASC LIMIT $n
)
SELECT * FROM good_but_weak
UNION ALL
SELECT * FROM bad_but_strong
ORDER BY disagreement, max_payload_kg DESC;
