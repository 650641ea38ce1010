"""rtcldl: real-time closed-loop deep learning (placeholder until the core lands)."""
__version__ = "0.1.0"
