-- Views over the Parquet shards (SPEC §10). da2_root() is the warehouse folder:
-- da2 defines it per connection (a bound variable); warehouse/da2.duckdb stores it.
-- The zero-row shard=_empty file of each table keeps every view valid on an empty warehouse.

CREATE OR REPLACE VIEW objects AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/objects/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW grasps AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/grasps/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW grasp_stats AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/grasp_stats/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW pairs AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/pairs/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW pair_stats AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/pair_stats/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW runs AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/runs/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW scenes AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/scenes/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW scene_pairs AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/scene_pairs/*/*.parquet', hive_partitioning = true, union_by_name = true);

CREATE OR REPLACE VIEW imported_qualities AS
SELECT * EXCLUDE (shard)
FROM read_parquet(da2_root() || '/tables/imported_qualities/*/*.parquet', hive_partitioning = true, union_by_name = true);
