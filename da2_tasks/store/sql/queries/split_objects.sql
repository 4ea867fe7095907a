-- The objects of split $split ('train', 'val' or 'test') of the splits table, in object_id order.
SELECT object_id, category, split FROM splits WHERE split = $split ORDER BY object_id;
