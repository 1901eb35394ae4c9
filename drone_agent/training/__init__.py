"""Fine-tuning the aerial person SSD (PyTorch on the CPU; the ``train`` extra). Inference never needs it."""
