"""Tuning the stack's settings of a vehicle file with Optuna studies over case suites (``merrow tune``)."""
