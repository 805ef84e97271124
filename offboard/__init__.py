"""ssnn-appc offboard: the SSNN-APPC controller of Liu et al. (IEEE Access, 2023) as a MAVLink offboard service."""

__version__ = "0.1.0"
