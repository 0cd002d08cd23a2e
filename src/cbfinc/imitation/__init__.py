"""Behaviour cloning of BIT* demonstrations: the sIL baseline of the paper's Table I.

:mod:`.demos` makes the demonstration set (BIT* paths in training scenes → observation-action
pairs), :mod:`.train` fits the policy, :mod:`.checkpoint` saves and loads it, :mod:`.policy`
holds its NumPy form and its :class:`~cbfinc.control.Controller`. Importing this package imports
neither torch nor OMPL; the method that plans with the policy is ``sil-rrt``
(:mod:`cbfinc.methods.sil`).
"""
