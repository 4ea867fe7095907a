-- One row per simulated lift: the paper's measures (higher = better: q_for = 1 − ω,
-- msv = σ_m, q_tor = cos θ_G, score = Q) and max_payload_kg next to the lift's success. The
-- input of the bootstrap over objects (da2_tasks.reports.physics).
SELECT
    s.object_id,
    s.pair_id,
    s.q_for,
    s.msv,
    s.q_tor,
    s.score,
    x.max_payload_kg,
    l.success
FROM pair_lifts l
JOIN pair_scores s USING (object_id, pair_id)
JOIN pair_physics x USING (object_id, pair_id)
ORDER BY s.object_id, s.pair_id;
