//! Signal figures: slices in, figures out. Imports nothing of ours.
