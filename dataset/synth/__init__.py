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

from dataset.synth.api import DEFAULT_SEED, Scene, cache_dir, demo_recording, generate_scene, write_scene
from dataset.synth.scene import SYNTH_VERSION, SceneConfig, Simulator
from dataset.synth.sensor import SensorConfig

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
