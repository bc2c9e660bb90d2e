"""Reusable Qt views that know nothing about where their data comes from."""
