"""smnet-cli: learn and apply the inverse map from a shape-morphing device's surface to its commands."""

__version__ = "0.1.0"
