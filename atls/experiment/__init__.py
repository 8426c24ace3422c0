"""Experiments: the config, preparing and running its runs, their metrics, comparing scalers.

Imports only the layers below it (:mod:`atls.scalers`, :mod:`atls.sim`, :mod:`atls.core`).
"""
