-- Objects per split of the splits table (empty when no splits were made).
SELECT split, count(*) AS n_objects FROM splits GROUP BY split ORDER BY split;
