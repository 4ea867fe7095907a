-- The trained models, latest first: architecture, size, what it trained on (train_on; a model
-- trained before that field: scene_pairs), the epochs trained and the epoch kept (the best
-- validation success AP where known, else balanced accuracy), the samples it was trained and
-- validated on, where and how long it trained, and how many val / test predictions
-- `da2 evaluate` stored for it.
SELECT
    m.model_id, m.kind, m.widths,
    coalesce(json_extract_string(m.train_config_json, '$.train_on'), 'scene_pairs') AS train_on,
    m.n_parameters, m.split_hash, m.epochs, m.best_epoch,
    m.n_train_pairs, m.n_val_pairs, m.device, m.seconds, m.finished_at,
    (SELECT count(*) FROM predictions p WHERE p.model_id = m.model_id AND p.split = 'val')
        AS n_val_predictions,
    (SELECT count(*) FROM predictions p WHERE p.model_id = m.model_id AND p.split = 'test')
        AS n_test_predictions
FROM models m
ORDER BY m.finished_at DESC, m.model_id;
