"""Latent action spaces for the throwing environment (autoencoder, PCA, GPR residual)."""
