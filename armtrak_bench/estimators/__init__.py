"""Estimators: one module per estimator; each has a config conf/estimator/NAME.yaml (``_target_``)."""
