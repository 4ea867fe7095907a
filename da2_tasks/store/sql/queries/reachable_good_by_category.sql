-- Dual-arm reachability per category (README "Dual-arm reachability"): of each category's
-- scene pairs, how many the arm setup $setup can execute, and how many of the "good" ones
-- (pair_scores.label = 2) it can. $usable_only = true counts only usable scene pairs
-- (visible in both closing volumes and free of the table: the training samples). The last
-- row, category '(all)', is the whole warehouse.
WITH rows AS (
    SELECT o.category, r.reachable, s.label
    FROM scene_reach r
    JOIN scene_pairs sp ON sp.scene_id = r.scene_id AND sp.pair_id = r.pair_id
    JOIN pair_scores s ON s.object_id = r.object_id AND s.pair_id = r.pair_id
    JOIN objects o ON o.object_id = r.object_id
    WHERE r.setup = $setup AND (sp.usable OR NOT $usable_only)
)
SELECT
    coalesce(category, '(all)') AS category,
    count(*) AS n_pairs,
    count(*) FILTER (WHERE reachable) AS n_reachable,
    avg(reachable::INTEGER) AS share_reachable,
    count(*) FILTER (WHERE label = 2) AS n_good,
    count(*) FILTER (WHERE label = 2 AND reachable) AS n_good_reachable,
    (count(*) FILTER (WHERE label = 2 AND reachable))::DOUBLE
        / nullif(count(*) FILTER (WHERE label = 2), 0) AS share_good_reachable,
    (count(*) FILTER (WHERE label = 2 AND reachable))::DOUBLE
        / nullif(count(*), 0) AS share_reachable_and_good
FROM rows
GROUP BY ROLLUP (category)
ORDER BY category IS NULL, category;
