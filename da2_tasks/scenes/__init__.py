"""Stage 4 — scenes: the object standing on a table (``placement``), two antipodal depth cameras
(``cameras``), offscreen rendering to point clouds (``render``), closing-volume crops
(``crops``), the canonical object frame (``canonical``), and one scene end to end (``compose``)."""
