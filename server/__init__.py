"""Web server of the simulator: FastAPI app, real-time loop, viser scene."""
