"""Mixture models on arrays only: GMM (scikit-learn), GMR, TP-GMM, frame relevance."""
