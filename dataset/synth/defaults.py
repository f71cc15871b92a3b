"""Constants of the synthetic scenes that light modules (the command line) need without the renderer."""

DEFAULT_SEED = 7  # the demo scene's seed and ``esuav synth``'s default
# the scene families of dataset/synth/families.py (training families first, then the held-out ones)
FAMILY_NAMES = ("quad-urban", "hexa-buildings", "mixed-streets", "clutter-foliage", "fixed-wing-buildings",
                "small-sky", "fixed-wing-sky", "tiny-drones", "flock", "windy-noisy")
# the named sensor presets of dataset/synth/families.py (``esuav synth --sensor``)
SENSOR_NAMES = ("clean", "noisy")
