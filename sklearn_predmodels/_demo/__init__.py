"""The demo behind ``python -m sklearn_predmodels``: one module per chapter."""

# (module, title) in the order of the dissertation
CHAPTERS = [
    ("_features", "Panoramic image features (sections 2.1, 3.1)"),
    ("_ch2", "Chapter 2: GP feature maps, ML localization, backward elimination"),
    ("_ch3", "Chapter 3: group lasso localization + EKF / particle filter"),
    ("_ch4", "Chapter 4: dynamic GP implicit surfaces of a growing AAA"),
    ("_ch5_pcm", "Chapter 5: PCM surrogate of the growth-and-remodeling simulator"),
    ("_ch5_dbn", "Chapter 5: DBN forecasting of maximum-diameter curves"),
    ("_ch5_mixed_effects", "Chapter 5: mixed-effects growth baseline"),
]
