"""Fuzz targets, their corpus and their runner (see README, "Fuzzing")."""
