# The paper's Table II trainer: every field at the schema's default. Reproduces the committed
# Table III runs bit for bit.
{}
