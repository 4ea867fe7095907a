-- One row per pair with a payload label: the paper's measures (each oriented so that higher
-- means better: q_for = 1 − ω, msv = σ_m, q_tor = cos θ_G, score = Q) next to payload_ok and
-- max_payload_kg. The input of the bootstrap over objects (da2_tasks.reports.physics).
SELECT object_id, pair_id, q_for, msv, q_tor, score, payload_ok, max_payload_kg
FROM pair_payload  -- views_stats.sql
ORDER BY object_id, pair_id;
