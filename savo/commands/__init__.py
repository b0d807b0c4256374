"""The commands that chain savo's stages: ``savo ablate`` (with its claims), ``savo demo``, ``savo predict``
and ``savo export``; the stages themselves are the subpackages kitti, synth, prep, train and eval."""
