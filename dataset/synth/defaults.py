"""Constants of the synthetic scenes that light modules (the command line) need without the renderer."""

DEFAULT_SEED = 7  # the demo scene's seed and ``esuav synth``'s default
