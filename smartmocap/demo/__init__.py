"""``smartmocap demo``: the whole method end to end on a synthetic scene, with a report.

No licensed asset and no network: the built-in walk, the stand-in body model and the shipped
priors. :func:`run_demo` (``run.py``) checks the settings (``plan.py``: :class:`DemoConfig`,
:func:`plan_demo`), then runs five steps, each its own function:

1. ``steps.synthesize``: a multi-camera scene (default: the ``phones`` rig, 2 static + 2 handheld
   moving cameras) with ground truth, into ``<out>/scene/`` (``smartmocap synth``'s folder);
2. ``steps.fit_scene``: the fit with the default schedule into ``<out>/fit/`` (``smartmocap fit``'s
   folder: result.npz, stages/, summary.json, config.yaml), its progress from the fitter's
   ``on_stage`` callback;
3. ``steps.evaluate_scene``: the paper's metrics against the truth and the reprojection residuals
   (``eval/metrics.py``), into ``<out>/metrics.md`` (``eval/tables.py``) and ``<out>/metrics.json``;
4. ``pictures.render_pictures``: per camera a few frames with the fitted mesh and the keypoints
   (``viz/demo_pictures.py`` on ``viz/overlay.py``), the 3D scene with the truth at one frame
   (``viz/scene3d.py``) and a plot of the root trajectories and camera centres, into
   ``<out>/pictures/``, and ``<out>/viewer.html``;
5. ``report.write_report``: ``<out>/report.md`` and ``<out>/report.html`` (images embedded) with the
   metric table, the timings, the command and the machine (``machine.py``); the report is built
   once as a ``document.Document`` and written as markdown and through the ``report.html`` template.

``<out>/demo_config.yaml`` is the resolved :class:`DemoConfig` (``smartmocap demo --config`` reads
it back). An existing non-empty ``out`` is refused unless ``overwrite``, which removes only the
demo's own entries (:data:`OUTPUTS`) and leaves any other file there alone.
"""

from smartmocap.demo.machine import cpu_name, machine_info
from smartmocap.demo.plan import OUTPUTS, DemoConfig, Plan, clear_outputs, plan_demo, scale_iterations
from smartmocap.demo.run import run_demo

__all__ = ["OUTPUTS", "DemoConfig", "Plan", "clear_outputs", "cpu_name", "machine_info", "plan_demo", "run_demo",
           "scale_iterations"]
