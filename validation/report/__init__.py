"""The validation report, the suite's main job (``python -m validation.report``)."""
