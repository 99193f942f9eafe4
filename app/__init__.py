"""pancoat: DEM of bi-convex tablets in a rotating pan coater."""
from ._version import __version__
