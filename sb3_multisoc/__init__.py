"""sb3-multisoc: Stable-Baselines3 plugin for multi-robot social navigation on MultiCrowdNav."""

__version__ = "0.1.0"
