"""models: GoalNet, the network that predicts the tip-to-goal vector from a microscope frame and a clicked
pixel; its data, labels, training, evaluation and the shipped checkpoint (docs/ARCHITECTURE.md)."""
