# Fig. 7: two jammers, three adversaries (leader + 2 followers).
name: paper_2v3
world:
  num_adversaries: 3
