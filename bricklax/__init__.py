"""bricklax: design-adaptive robotic bricklaying in batched MuJoCo-MJX, trained by DAgger + SAC."""

__version__ = "0.1.0"
