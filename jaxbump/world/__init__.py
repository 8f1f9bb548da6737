"""The scene and what is computed from it alone: exact planar geometry, the TOML scene format,
the bump surface (eq. 3), the scene as arrays for traced code, and the CSV writer."""
