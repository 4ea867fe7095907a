-- One row per pair with a payload label: the paper's measures (each oriented so that higher
-- means better: q_for = 1 − ω, msv = σ_m, q_tor = cos θ_G, score = Q) next to payload_ok and
-- max_payload_kg. The input of the bootstrap over objects (da2_tasks.reports.physics).
SELECT
    s.object_id,
    s.pair_id,
    s.q_for,
    s.msv,
    s.q_tor,
    s.score,
    x.payload_ok,
    x.max_payload_kg
FROM pair_scores s
JOIN pair_physics x USING (object_id, pair_id)
ORDER BY s.object_id, s.pair_id;
