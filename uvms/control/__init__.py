"""Controllers of the closed loop (thesis chapter 3): sliding mode, kinematic, event-based vehicle."""
