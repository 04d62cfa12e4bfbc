"""Read (thesis §5.2): depth frame -> people -> head -> features -> fusion -> L/!L and target.

Also the training data and evaluation of the fusion, and the shipped model (``models/``).
"""
