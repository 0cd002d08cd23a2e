"""Run infrastructure, below every robotics layer: what a long run needs whatever it computes.

* :mod:`.executor` - one executor for every long run (a local spawn pool or Ray,
  :mod:`.executor_ray`); :mod:`.jobs` - the job and the worker side of every backend;
* :mod:`.output_lock` - one writer per output folder;
* :mod:`.resumable` - trials run resumably into a sorted JSONL rows file; :mod:`.row_files` - the
  row checks and the reading every row format shares;
* :mod:`.provenance` - the source revision and the trained files' hash a row records.

Nothing here imports a robot, a scene, a planner or a method: data collection
(:mod:`cbfinc.cbf.collect`), the demonstrations (:mod:`cbfinc.imitation.demos`) and the
experiments all build on it.
"""
