"""Named scene families: parameter ranges of :class:`~dataset.synth.scene.SceneConfig` that make a kind of scene.

A family sets the drone models and their size, speed and rotor-rate ranges, the background, how much of each
clutter there is (cars, walkers, birds, trees), the birds' size and gliding, the wind in the foliage and the
sensor's noise, threshold spread and refractory spread. Each scene of a family draws its drones, birds and
trees from those ranges with its own seed. ``esuav synth --family NAME`` and ``generate_scene(family=NAME)``
apply a family; without one the scene is the default scene.

The families are split in two (docs/detector.md, "Default weights"): the verifier and the detector's defaults
are trained and chosen on the ``TRAIN`` families and judged on the ``HELD_OUT`` families, which differ from
them in drone model (fixed-wing), size (2-12 px), background (open sky) and clutter (flocks, strong wind with
a noisy sensor).

========================= ============ ==================== ======================================================
family                    split        drones               scene
========================= ============ ==================== ======================================================
``quad-urban``            train        quad, 8-40 px        the default city view
``hexa-buildings``        train        hexa, 10-40 px       tall buildings close by, more trees, some wind
``mixed-streets``         train        quad + hexa, 6-30 px a deep street: twice the cars and walkers
``clutter-foliage``       train        quad, 10-32 px       three times the trees in stronger wind, more birds
``fixed-wing-sky``        held out     fixed-wing, 14-40 px open sky, fast flight (100-450 px/s), birds
``tiny-drones``           held out     quad + hexa, 2-12 px the city view
``flock``                 held out     quad + hexa, 10-30 px open sky with six times the birds, larger, gliding
``windy-noisy``           held out     quad, 8-30 px        buildings, trees in a gale, a noisy sensor with
                                                            spread thresholds and refractory periods
========================= ============ ==================== ======================================================
"""

from __future__ import annotations

from dataset.errors import EsuavError
from dataset.synth.sensor import SensorConfig

_NOISY = SensorConfig(noise_hz=0.6, threshold_sigma=0.06, refractory_sigma_us=60.0, hot_pixels_per_mpx=60.0)

FAMILIES: dict[str, dict] = {
    "quad-urban": dict(drone_models=("quad",), drone_span_px=(8.0, 40.0), background="urban"),
    "hexa-buildings": dict(drone_models=("hexa",), drone_span_px=(10.0, 40.0), rotor_hz=(25.0, 70.0),
                           background="buildings", trees=1.5, wind=1.5),
    "mixed-streets": dict(drone_models=("quad", "hexa"), drone_span_px=(6.0, 30.0), background="streets",
                          cars=2.0, pedestrians=2.0),
    "clutter-foliage": dict(drone_models=("quad",), drone_span_px=(10.0, 32.0), rotor_hz=(40.0, 110.0),
                            trees=3.0, wind=2.5, birds=2.0),
    "fixed-wing-sky": dict(drone_models=("fixed-wing",), drone_span_px=(14.0, 40.0),
                           drone_speed_px_s=(100.0, 450.0), rotor_hz=(50.0, 120.0), background="sky", birds=2.0),
    "tiny-drones": dict(drone_models=("quad", "hexa"), drone_span_px=(2.0, 12.0), background="urban"),
    "flock": dict(drone_models=("quad", "hexa"), drone_span_px=(10.0, 30.0), background="sky", birds=6.0,
                  bird_span_px=(10.0, 34.0), bird_glide=0.5),
    "windy-noisy": dict(drone_models=("quad",), drone_span_px=(8.0, 30.0), background="buildings", trees=3.0,
                        wind=4.0, sensor=_NOISY),
}
TRAIN = ("quad-urban", "hexa-buildings", "mixed-streets", "clutter-foliage")
HELD_OUT = ("fixed-wing-sky", "tiny-drones", "flock", "windy-noisy")


def family_overrides(name: str) -> dict:
    """The :class:`SceneConfig` fields family ``name`` sets (plus ``family=name``).

    Raises:
        EsuavError: unknown family.
    """
    if name not in FAMILIES:
        raise EsuavError(f"unknown scene family {name!r} (families: {', '.join(FAMILIES)})")
    return {**FAMILIES[name], "family": name}
