"""Kermitbot's study server."""
