"""Published ShapeNet results of Mariotti & Bilen (2020), for reference in reports only.

Different data (ShapeNet renders, 64x64, their networks): not comparable in absolute terms
with procedural datasets. Values are (Acc@30 in %, MedErr in degrees).
"""

TABLE1 = {  # (method, labels %) -> {category: (acc, err)}
    ("regression", 100): {"aeroplane": (87.3, 6.9), "car": (89.3, 6.2), "chair": (88.9, 8.4)},
    ("ours", 100): {"aeroplane": (87.3, 6.1), "car": (91.4, 4.6), "chair": (89.7, 7.8)},
    ("regression", 25): {"aeroplane": (80.7, 8.9), "car": (79.4, 9.8), "chair": (80.8, 12.2)},
    ("ours", 25): {"aeroplane": (84.9, 6.4), "car": (86.6, 5.8), "chair": (86.2, 8.5)},
    ("regression", 10): {"aeroplane": (75.6, 12.1), "car": (72.3, 13.1), "chair": (71.8, 16.5)},
    ("ours", 10): {"aeroplane": (83.2, 6.5), "car": (83.7, 6.4), "chair": (81.0, 9.4)},
    ("regression", 5): {"aeroplane": (70.4, 15.1), "car": (65.9, 17.7), "chair": (68.4, 19.2)},
    ("ours", 5): {"aeroplane": (81.4, 7.4), "car": (73.8, 9.0), "chair": (76.3, 15.1)},
    ("regression", 1): {"aeroplane": (54.2, 29.5), "car": (45.1, 36.3), "chair": (59.1, 28.6)},
    ("ours", 1): {"aeroplane": (64.9, 17.1), "car": (62.4, 14.5), "chair": (57.9, 25.1)},
}
TABLE2 = {
    ("mean_teacher", 10): {"aeroplane": (81.4, 10.3), "car": (72.4, 13.8),
                           "chair": (68.9, 19.0)},
    ("ours", 10): TABLE1[("ours", 10)],
    ("mean_teacher", 1): {"aeroplane": (28.9, 44.0), "car": (8.5, 67.7), "chair": (34.3, 39.5)},
    ("ours", 1): TABLE1[("ours", 1)],
}
TABLE3 = {  # views per model at 10% labels
    ("ours", 2): {"aeroplane": (56.9, 25.1), "car": (40.7, 39.1), "chair": (30.1, 44.7)},
    ("ours", 5): {"aeroplane": (59.1, 23.4), "car": (48.0, 32.6), "chair": (49.0, 30.5)},
    ("ours", 10): {"aeroplane": (34.4, 45.2), "car": (54.4, 26.1), "chair": (26.7, 49.2)},
}
PUBLISHED = {"table1": (TABLE1, "labels"), "table2": (TABLE2, "labels"),
             "table3": (TABLE3, "views")}
