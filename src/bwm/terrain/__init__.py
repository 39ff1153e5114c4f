"""Terrain: oriented boxes, their files, and the annotation pipeline of paper 3.3."""

from bwm.terrain.box import Box, Terrain, load_terrain, save_terrain

__all__ = ["Box", "Terrain", "load_terrain", "save_terrain"]
