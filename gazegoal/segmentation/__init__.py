"""The segmentation stage: a dataset's gaze in, its demos' sub-task boundaries out.

    segment.py      the segmenter (pure numpy): SegmenterConfig, GazeSegmenter, Segmentation
    features.py     gaze-crop features (CLIP, or an ImageNet encoder that installs offline; torch)
    pipeline.py     a whole dataset segmented and its boundaries written back
    metrics.py      how good a segmentation is: consistency across demos, accuracy against the truth
    experiments.py  the paper's ablation table, the hyperparameter sweep and peer segmenters
    operators.py    a simulated dataset's gaze re-synthesised under another operator preset
    plots.py        the segmentation's figures (change scores, the strip, sweep heatmaps, the
                    viewer's still)

Nothing is imported here: ``import gazegoal.segmentation.segment`` loads numpy and bottleneck,
not h5py nor torch.
"""
