"""Transcription of a hybrid gait problem into a nonlinear program (multiple shooting over the domain sequence)."""
