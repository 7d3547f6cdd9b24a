# Fig. 4 beamwidth variant: 15 deg main lobe.
name: paper_2v2_beam15
beam:
  beamwidth_deg: 15
