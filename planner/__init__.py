"""HARP numerical core: terrain maps, energy model, air-ground planner. Pure: arrays in, arrays out."""
