"""Stage 5 — learning (Dual-PointNetGPD): splits, the point-cloud loader, the models, training,
evaluation and best-pair selection on a raw cloud.

This subpackage is the only place torch is imported, and only inside the functions and modules
that need it: ``import da2_tasks`` never loads torch.
"""
