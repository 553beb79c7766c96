"""Muscles on OpenSim models: skeleton kinematics, muscle paths (chord chains), Hill-type force, static
optimisation and joint loads."""
