-- The objects an export writes: 'ok' objects with at least one kept pair, in object_id order.
SELECT o.object_id, o.source_name, o.source_sha256, o.source_set, o.category, o.scale, o.mesh_path, o.watertight
FROM objects o
WHERE o.status = 'ok' AND EXISTS (SELECT 1 FROM pairs p WHERE p.object_id = o.object_id)
ORDER BY o.object_id;
