"""Elicit: study protocols, the robot's cues, interaction zones and the cue gate."""
