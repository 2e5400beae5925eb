"""Readers and writers at the file boundary: units, angle order and timestamps convert here."""
