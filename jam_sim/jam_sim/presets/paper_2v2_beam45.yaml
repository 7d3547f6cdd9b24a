# Fig. 4 beamwidth variant: 45 deg main lobe.
name: paper_2v2_beam45
beam:
  beamwidth_deg: 45
