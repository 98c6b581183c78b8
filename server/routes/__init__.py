"""One APIRouter per concern: teleop, state, sim (and the environment), control settings, runs, pages."""
