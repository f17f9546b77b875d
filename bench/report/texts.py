"""The prose of a report: the text under each section's title (bench/report/build.py
puts them in order), kept apart from the code that assembles the tables."""

from bench.report.tables import COLLAPSE_BELOW

VERDICT_TEXT = (
    "The planned contrasts: the pairs of arms of one category and label percent that "
    "differ in one thing (the method, or one setting such as the augmentation). Each has "
    "one word, on Acc@30 (`bench/verdicts/rule.py`): **B ahead** / **A ahead** (B: the "
    "first-named arm) when the paired t-test's adjusted p is under α (α/looks for a sweep "
    "in rounds) and the 95% interval that also covers the sampling of the fixed test models "
    "excludes 0; **equivalent within ±m** when the two one-sided tests (TOST) give an "
    "adjusted p under that level and the (1 − 2 × level) interval with the test models lies "
    "inside ±m (90% for one look at α = 0.05); both words where both pass. The t-tests and "
    "the TOSTs of a question's whole family are adjusted together (Holm's step-down with "
    "Shaffer's count: a contrast's two nulls cannot both be true), so the chance of any "
    "false word, either kind, is at most α. Otherwise **undecided**, with the pairs that "
    "would detect a difference of δ at 80% power at level α/K (K: the family's size) given "
    "the observed spread, or, where the pairs already would, the difference seen. No verdict "
    "under 5 pairs. A contrast decided at an earlier look shows that look's difference and, "
    "after it, that of all the pairs the records hold. "
    "The interval with the test models adds the variance over test models of each "
    "model's seed-mean difference, over the number of models, to the squared standard "
    "error over seeds. MedErr is secondary and has no verdict words (Paired differences).\n")

COLLAPSE_TEXT = (
    f"A run has collapsed when its test Acc@30 is under {COLLAPSE_BELOW:.1f}%, the "
    "most a constant prediction can score when the test azimuths spread round the circle. "
    "A collapse is a seed's whole result, so it moves a paired mean by its full size over "
    "the pairs; the verdicts keep them (the engine's error-rate simulation, "
    "tests/sweep/test_error_rate.py, holds α with collapses in every arm).\n")

FLIPS_TEXT = ("Test split: the share of errors above 150°, and Acc@30 if a prediction could "
              "also match the true camera turned 180° in azimuth. The last column is how much "
              "of the Acc@30 shortfall the paper's §4.4 symmetric solution explains.\n")

ANGLES_TEXT = ("Test split, from each run's predictions: the median absolute error of each "
               "angle (azimuth the short way round), and the share of azimuth errors of "
               "60-120°, a side view taken for a front or back one or the other way round.\n")

MIRRORS_TEXT = (
    "Test split, from each run's predictions: the Acc@30 points gained if a prediction could "
    "also match the true camera mirrored in a vertical plane through the object: the plane "
    "of the 90° and 270° cameras (azimuth a taken for 180° − a, the fold in the 1% azimuth "
    "scatters) or the plane of the 0° and 180° cameras (a taken for −a). In the procedural "
    "families, whose front faces the 0° camera, the first takes a view from the front for "
    "one from the back on the same side, the second a left view for a right one. The flips "
    "above are both mirrors at once.\n")

SELECTIVE_TEXT = (
    "Methods that say how sure they are of each test image (FisherMatch: the entropy of its "
    "distribution): Acc@30 (%) and MedErr (°) of the images each run is surest of, mean ± "
    "std (n) over seeds, then the AUROC of the uncertainty for telling errors above 30° from "
    "the rest (1: every such error is less sure than every right answer; 0.5: chance). A "
    "method whose uncertainty ranks its errors gains Acc@30 as it keeps fewer images.\n")

FACING_TEXT = ("Each test model's mean absolute azimuth error (the short way round) over its "
               "views and the runs at 100% labels, worst first: a model whose error is near "
               "180° is likely turned round against the others in the dataset (flagged above "
               "150°).\n")
