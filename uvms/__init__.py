"""uvms: underwater vehicle-manipulator system simulator (Andresen 2014)."""
