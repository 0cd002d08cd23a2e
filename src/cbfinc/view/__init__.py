"""Seeing a plan: the robots' visual meshes, a plan as frames, the HTML replay, the 3-D viewer.

* :mod:`.meshes` - the URDF's visual meshes, decimated and cached on disk;
* :mod:`.recording` - :class:`~.recording.Recording`: what is drawn (frames, clearance, h,
  |u − u_nom|, the search tree), saved as ``view.npz`` in a run folder;
* :mod:`.replay` - ``replay.html``, one self-contained file (its own WebGL renderer,
  ``replay.js``);
* :mod:`.viewer` - :class:`~.viewer.PlanViewer`, the interactive viewer on a viser server.

Nothing here is imported by planning; ``cbfinc plan`` imports it after printing its answer.
See docs/viewer.md.
"""
