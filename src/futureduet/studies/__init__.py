"""The paper's controlled studies at embedded scale: the wrist-pathway study and the factorial
study of main-view targets x wrist pathways (`futureduet study run`, docs/studies.md)."""
