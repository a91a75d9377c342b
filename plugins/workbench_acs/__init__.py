"""Analytical contact score (paper 3.1.3-3.1.4): to be filled."""
