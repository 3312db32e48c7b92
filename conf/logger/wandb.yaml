backend: wandb
wandb_mode: offline
