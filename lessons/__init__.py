"""The lessons (``lessons/NN_*.py``, scripts run as files), their page builder (``python -m lessons.build``)
and the collision puzzles (``python -m lessons.puzzles``)."""
