"""Parametric shape generators for the paper's training and validation objects (to be filled by the dataset work)."""
