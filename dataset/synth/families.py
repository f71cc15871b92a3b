"""Named scene families: parameter ranges of :class:`~dataset.synth.scene.SceneConfig` that make a kind of scene.

A family sets the drone models and their size, speed and rotor-rate ranges, the background, how much of each
clutter there is (cars, walkers, birds, trees), the birds' size and gliding, the wind in the foliage and the
sensor's noise, threshold spread and refractory spread. Each scene of a family draws its drones, birds and
trees from those ranges with its own seed. ``esuav synth --family NAME`` and ``generate_scene(family=NAME)``
apply a family; without one the scene is the default scene.

The families are split in two (docs/detector.md, "Scene families and the split"): the verifier and the
detector's defaults are trained and chosen on the ``TRAIN`` families and judged on the ``HELD_OUT`` families.
The split is compositional: every factor value of a held-out family (drone model, size, background, clutter,
sensor) occurs in some training family, but never in the held-out family's combination. Fixed wings are
trained on among buildings (``fixed-wing-buildings``) and judged over open sky; drones of 2-12 px are trained
on over the sky (``small-sky``) and judged in the city view; flocks are trained on with fixed wings among
buildings and judged with multirotors over the sky; the gale and the noisy sensor are trained on apart and
judged together.

======================== ========== ========================== ==================================================
family                   split      drones                     scene
======================== ========== ========================== ==================================================
``quad-urban``           train      quad, 8-40 px              the default city view
``hexa-buildings``       train      hexa, 10-40 px             tall buildings close by, more trees, some wind
``mixed-streets``        train      quad + hexa, 6-30 px       a deep street: twice the cars and walkers
``clutter-foliage``      train      quad, 10-32 px             three times the trees in a gale, more birds
``fixed-wing-buildings`` train      fixed-wing, 14-40 px, fast buildings, a flock (six times the birds, larger,
                                                               gliding), the noisy sensor
``small-sky``            train      quad + hexa, 2-16 px       open sky, twice the birds
``fixed-wing-sky``       held out   fixed-wing, 14-40 px, fast open sky, twice the birds
``tiny-drones``          held out   quad + hexa, 2-12 px       the city view
``flock``                held out   quad + hexa, 10-30 px      open sky with a flock
``windy-noisy``          held out   quad, 8-30 px              buildings, trees in a gale, the noisy sensor
======================== ========== ========================== ==================================================

The noisy sensor: noise 0.6 Hz/px, threshold sigma 0.06, refractory spread 60 us, 60 hot pixels per Mpx.
"""

from __future__ import annotations

from dataset.errors import EsuavError
from dataset.synth.sensor import SensorConfig

_NOISY = SensorConfig(noise_hz=0.6, threshold_sigma=0.06, refractory_sigma_us=60.0, hot_pixels_per_mpx=60.0)
# the sensors a scene can be given by name after its family (``esuav synth --sensor``): the families' two
SENSORS: dict[str, SensorConfig] = {"clean": SensorConfig(), "noisy": _NOISY}

FAMILIES: dict[str, dict] = {
    "quad-urban": dict(drone_models=("quad",), drone_span_px=(8.0, 40.0), background="urban"),
    "hexa-buildings": dict(drone_models=("hexa",), drone_span_px=(10.0, 40.0), rotor_hz=(25.0, 70.0),
                           background="buildings", trees=1.5, wind=1.5),
    "mixed-streets": dict(drone_models=("quad", "hexa"), drone_span_px=(6.0, 30.0), background="streets",
                          cars=2.0, pedestrians=2.0),
    "clutter-foliage": dict(drone_models=("quad",), drone_span_px=(10.0, 32.0), rotor_hz=(40.0, 110.0),
                            trees=3.0, wind=4.0, birds=2.0),
    "fixed-wing-buildings": dict(drone_models=("fixed-wing",), drone_span_px=(14.0, 40.0),
                                 drone_speed_px_s=(100.0, 450.0), rotor_hz=(50.0, 120.0), background="buildings",
                                 birds=6.0, bird_span_px=(10.0, 34.0), bird_glide=0.5, sensor=_NOISY),
    "small-sky": dict(drone_models=("quad", "hexa"), drone_span_px=(2.0, 16.0), background="sky", birds=2.0),
    "fixed-wing-sky": dict(drone_models=("fixed-wing",), drone_span_px=(14.0, 40.0),
                           drone_speed_px_s=(100.0, 450.0), rotor_hz=(50.0, 120.0), background="sky", birds=2.0),
    "tiny-drones": dict(drone_models=("quad", "hexa"), drone_span_px=(2.0, 12.0), background="urban"),
    "flock": dict(drone_models=("quad", "hexa"), drone_span_px=(10.0, 30.0), background="sky", birds=6.0,
                  bird_span_px=(10.0, 34.0), bird_glide=0.5),
    "windy-noisy": dict(drone_models=("quad",), drone_span_px=(8.0, 30.0), background="buildings", trees=3.0,
                        wind=4.0, sensor=_NOISY),
}
TRAIN = ("quad-urban", "hexa-buildings", "mixed-streets", "clutter-foliage", "fixed-wing-buildings", "small-sky")
HELD_OUT = ("fixed-wing-sky", "tiny-drones", "flock", "windy-noisy")


def sensor_preset(name: str) -> SensorConfig:
    """The sensor called ``name`` in :data:`SENSORS`.

    Raises:
        EsuavError: unknown name.
    """
    if name not in SENSORS:
        raise EsuavError(f"unknown sensor {name!r} (sensors: {', '.join(SENSORS)})")
    return SENSORS[name]


def family_overrides(name: str) -> dict:
    """The :class:`SceneConfig` fields family ``name`` sets (plus ``family=name``).

    Raises:
        EsuavError: unknown family.
    """
    if name not in FAMILIES:
        raise EsuavError(f"unknown scene family {name!r} (families: {', '.join(FAMILIES)})")
    return {**FAMILIES[name], "family": name}
