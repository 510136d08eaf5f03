"""The paper's frozen-checkpoint diagnostics (Sec. "Understanding the Effects of Structured
Prediction Targets"): where ActionDiT reads in the main view (attention readout: RR(O), RR(G),
OCE) and which regions influence the action (K/V intervention: R(O), R(G)). `futureduet
diagnose readout` runs both on matched queries from an embedded-benchmark dataset."""
