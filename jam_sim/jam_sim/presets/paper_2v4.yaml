# Fig. 7: two jammers, four adversaries (leader + 3 followers).
name: paper_2v4
world:
  num_adversaries: 4
