"""Command-line jobs (layer 7): ``train.py``, ``evaluate.py`` and the paper's experiment."""
