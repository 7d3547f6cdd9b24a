# The paper's Table II trainer: every field at the schema's default. Reproduces the committed
# Table III runs: the jamming and reward of the first updates exactly, the losses to float32 rounding
# (tests/test_recipes.py; README, "Training").
{}
