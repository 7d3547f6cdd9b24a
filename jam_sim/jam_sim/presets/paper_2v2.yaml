# The paper's main scenario: 2 jammers, leader + 1 follower, 30 deg beams, p_m = 0.1 (SPEC.md).
name: paper_2v2
