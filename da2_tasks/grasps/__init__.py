"""Stages 2–3 — grasps and pairs: the gripper as data (``gripper``), collision queries
(``collision``: gripper–mesh rays + FCL, gripper–gripper boxes), block antipodal sampling
(``sampling``), the dexterity measures (``measures``) and pairing with pruning (``pairing``)."""
