"""Statistics from committed SQL, one topic per module: every number (``collect``; ``physics``,
``learned_model`` and ``coverage`` for the payload labels, the learned model and the gaps), the
figures (``figures``), the Markdown/HTML document model (``document``), the one-page report
(``report``), the dataset card, manifest and licences (``card``), pictures of objects with their
best pairs (``pictures``) and of one scene (``scene_view``), and what ``da2 evaluate`` prints
and draws of a model (``learning``: ``learned_model``'s numbers and figures). ``stats``
re-exports the lot."""
