"""Concrete robots of the framework and their experiments."""
