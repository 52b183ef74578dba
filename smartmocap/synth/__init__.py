"""Synthetic multi-camera scenes with ground truth (``smartmocap synth``).

- :mod:`.motion`: the built-in procedural walk and AMASS-layout clips as SMPL parameters.
- :mod:`.rigs`: camera rigs (static ring, RICH-like, phones, drones, monocular) over time.
- :mod:`.noise`: the detector-like noise model.
- :mod:`.scene`: :func:`make_scene` renders one sequence folder plus its ``gt.npz``.
"""

from smartmocap.synth.scene import SceneSummary, SynthConfig, make_scene

__all__ = ["SceneSummary", "SynthConfig", "make_scene"]
