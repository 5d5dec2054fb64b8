image_size: 128
eval_every: 500
save_every: 100
val_clips: 60
lr_lora_head: 0.0005
lr_geometry: 0.002
clips_per_step: 1
