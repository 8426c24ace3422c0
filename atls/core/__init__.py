"""The paper's algorithm, with numpy and scipy only: the variable-structure filter
(:mod:`atls.core.filter`, :mod:`atls.core.pathfilter`), the kinematic bounds estimator
(:mod:`atls.core.bounds`, against the small :class:`atls.core.dynamics.Dynamics` protocol), the
look-ahead (:mod:`atls.core.lookahead`), paths and time-laws, and the scaler protocol.

The lowest layer: it imports no other part of atls, so that ``import atls.core`` loads no simulator.
"""
