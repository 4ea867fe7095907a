"""Statistics from committed SQL: figures, the report document, the dataset card and manifest
(``stats``), and pictures of objects with their best pairs (``pictures``)."""
