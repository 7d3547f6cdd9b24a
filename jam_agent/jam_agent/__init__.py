"""jam_agent: particle-filter beliefs and the frozen shared actor (library), and the agent node."""
