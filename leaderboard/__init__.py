"""The benchmark server and its hosted submissions."""
