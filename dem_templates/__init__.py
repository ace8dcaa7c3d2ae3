"""Jinja2 templates of DEM inputs (package data of hmpnm)."""
