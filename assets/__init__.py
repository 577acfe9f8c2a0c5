"""MJCF files of the desk, shipped inside the nvs_envs package as nvs_envs.assets."""
