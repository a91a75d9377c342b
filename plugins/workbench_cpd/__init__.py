"""CPD similarity (paper 3.2): to be filled."""
