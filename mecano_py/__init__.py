"""mecano_py: flexible-multibody analysis with geometrically exact beams."""

__version__ = "0.1.0"
