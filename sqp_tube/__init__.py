"""sqp_tube: real-time robust trajectory tracking of AUVs with tube-based NMPC."""
from sqp_tube import model, paths
from sqp_tube.params import AUVParams

__all__ = ["AUVParams", "model", "paths"]
__version__ = "0.1.0"
