-- One row per simulated lift: the paper's measures (higher = better: q_for = 1 − ω,
-- msv = σ_m, q_tor = cos θ_G, score = Q) and max_payload_kg next to the lift's success. The
-- input of the bootstrap over objects (da2_tasks.reports.physics).
SELECT object_id, pair_id, q_for, msv, q_tor, score, max_payload_kg, success
FROM lift_facts
ORDER BY object_id, pair_id;
