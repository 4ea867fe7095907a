-- The objects an export writes: 'ok' objects with at least one kept pair, in object_id order.
SELECT o.object_id, o.source_name, o.source_sha256, o.source_set, o.category, o.scale, o.mesh_path, o.watertight
FROM objects o
WHERE o.status = 'ok' AND o.object_id IN (SELECT object_id FROM object_pair_counts)
ORDER BY o.object_id;
