"""Reading what users bring: point cloud files (``clouds``)."""

from icgrasp_ros.io.clouds import CloudFileError, read_cloud

__all__ = ["CloudFileError", "read_cloud"]
