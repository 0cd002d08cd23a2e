"""Behaviour cloning of BIT* demonstrations: the sIL (state) and oIL (point-cloud) baselines.

:mod:`.demos` makes the demonstration set (BIT* paths in training scenes → observation-action
pairs), :mod:`.train` fits the policy, :mod:`.checkpoint` saves and loads it, :mod:`.policy`
(sIL) and :mod:`.cloud_policy` (oIL) hold its NumPy form and its
:class:`~cbfinc.control.Controller`. Importing this package imports neither torch nor OMPL; the
methods that plan with the policies are ``sil-rrt`` (:mod:`cbfinc.methods.sil`) and ``oil-rrt``
(:mod:`cbfinc.methods.oil`).
"""
