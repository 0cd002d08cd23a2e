"""Seeing a plan: the robots' visual meshes, a plan as frames, the HTML replay, the 3-D viewer,
the figures and the output folder of a plan.

* :mod:`.meshes` - the URDF's visual meshes, decimated and cached on disk;
* :mod:`.recording` - :class:`~.recording.Recording`: what is drawn (frames, clearance, h,
  |u − u_nom|, the search tree), saved as ``view.npz`` in a run folder;
* :mod:`.replay` - ``replay.html``, one self-contained file (its own WebGL renderer,
  ``replay.js``);
* :mod:`.viewer` - :class:`~.viewer.PlanViewer`, the interactive viewer on a viser server;
* :mod:`.figures` - path and clearance pictures (matplotlib);
* :mod:`.plan_report` - what ``cbfinc plan`` and ``cbfinc demo`` write: the summary, then the
  whole output folder (trajectory files, ``view.npz``, ``replay.html``, figures).

Nothing here is imported by planning. ``cbfinc plan`` imports :mod:`.plan_report` (which
imports only the file helpers until asked to write) for its summary, and the rest after
printing its answer.
See docs/viewer.md.
"""
