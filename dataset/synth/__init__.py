"""Synthetic anti-UAV event scenes with ground truth (an event-camera simulation, not a point sprinkler).

A static 1280x720 camera looks at a city skyline; drones (body, spinning rotors, faint arms), cars, pedestrians,
flapping birds and swaying trees move in front of it. The log intensity is rendered at ``render_hz`` (1 kHz by
default) only where objects are, and each pixel fires events at the interpolated times its log intensity
crosses its own contrast thresholds, with a refractory period; background activity and hot pixels are added.
Every event knows what caused it: ``label``/``target`` are exact, and per-millisecond truth tables give each
drone's centre and box (``gt_drones``) and each emitting part (``gt_parts``). See docs/synth.md.

    from dataset.synth import generate_scene, write_scene, demo_recording
    scene = generate_scene(seed=1, duration_s=1.0, drones=2)          # in memory
    write_scene("scene.h5", raw_out="scene.raw", seed=1, duration_s=60, drones=3)   # streamed
    path = demo_recording()                                              # cached demo scene
"""

import importlib

# Names resolve on first use (PEP 562), so that ``esuav --help`` and the other commands, which only need
# DEFAULT_SEED, do not import OpenCV and SciPy with the renderer.
_WHERE = {
    "DEFAULT_SEED": "dataset.synth.defaults", "Scene": "dataset.synth.api", "cache_dir": "dataset.synth.api",
    "demo_recording": "dataset.synth.api", "generate_scene": "dataset.synth.api", "write_scene": "dataset.synth.api",
    "SYNTH_VERSION": "dataset.synth.scene", "SceneConfig": "dataset.synth.scene", "Simulator": "dataset.synth.scene",
    "SensorConfig": "dataset.synth.sensor",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'dataset.synth' has no attribute {name!r}")


__all__ = [
    "DEFAULT_SEED",
    "SYNTH_VERSION",
    "Scene",
    "SceneConfig",
    "SensorConfig",
    "Simulator",
    "cache_dir",
    "demo_recording",
    "generate_scene",
    "write_scene",
]
