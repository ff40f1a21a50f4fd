"""The core's foundation: the formation, the catalogue of formations, the affine map, the settings, errors and argument checks."""
