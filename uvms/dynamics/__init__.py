"""UVMS dynamics (thesis section 2.4): rigid body, added mass, damping, restoring forces, current."""
