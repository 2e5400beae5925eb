"""Helpers shared by the test modules (and by research/): not tests themselves."""
