"""gradelastic_env: elastic bodies on a gradational voxel mesh, as Gymnasium environments."""
