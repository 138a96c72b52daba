"""Scene data files of the virtual rig (TOML), loaded by name with ``load_scene``."""
