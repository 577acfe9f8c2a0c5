"""MJCF files of the desk."""
