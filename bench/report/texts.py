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


# Each section's title and the text under it, by section (build.py's SECTIONS).
LABELLED = ("What the label percents mean",
            "A label percent is of the training models (every view of a labelled model is "
            "labelled). The labelled training models and the labelled validation images each "
            "setting gave, over its runs:\n")
VERDICTS = ("Verdicts", VERDICT_TEXT)
COLLAPSED = ("Collapsed runs", COLLAPSE_TEXT)
ACROSS_CATEGORIES = (
    "Across categories",
    "One answer beside the per-category verdicts: each arm against the reference arm "
    "(augmented regression where it ran) over every category of a dataset and setting "
    "(`bench/verdicts/aggregate.py`). The aggregate "
    "ΔAcc@30 is the mean over categories of the mean paired difference; P(improvement) is "
    "the mean over categories of the chance that a run of the arm beats a run of the "
    "reference (ties count half). The intervals are stratified bootstrap percentile "
    "intervals (runs resampled within each category). Descriptive: no verdict words.\n")
TRANSFER = (
    "Does the ordering transfer between datasets?",
    "Each planned contrast (Verdicts) of a category on one dataset beside the same "
    "contrast on another: its difference, interval and verdict on each, and how far the "
    "two differences are apart (Welch's t on the two estimates, each with a standard "
    "error that covers its own test models, since the datasets' runs see different "
    "models and are not paired). \"yes\": the same decided verdict on both; \"only on\": "
    "decided on one; \"reversed\": ahead both ways.\n")
GAPS = (
    "The same arm on each dataset",
    "Each arm's test numbers on one dataset and on another, and the gap between them: "
    "Welch's t (the datasets' runs see different models, so they are not paired), whose "
    "Acc@30 standard errors cover each dataset's test models as well as its seeds. "
    "Descriptive: unadjusted, no verdict. At 100% labels it says how much harder one "
    "dataset is than the other.\n")
PAIRED = (
    "Paired differences",
    "B − A over the seeds both have (a seed fixes the labelled subset, so a pair saw the "
    "same labels): mean difference, its 95% t interval and the paired t-test (neither "
    "reported under 3 pairs), for planned contrasts the Holm-adjusted t and TOST p-values "
    "and the verdict (see Verdicts; the other pairs are exploratory: unadjusted, no "
    "verdict), and the Wilcoxon signed-rank test (not reported under 5 pairs). MedErr: "
    "unadjusted and without verdict. Positive ΔAcc@30 and negative ΔMedErr favour B.\n")
SPREAD = (
    "Where the spread comes from",
    "Arms run on crossed label seeds (which models are labelled, for training and for "
    "validation) and seeds (initialisation and draw order): the standard deviation of "
    "test Acc@30 (points) that each explains, from the two variance components of a "
    "one-way random-effects model with the label seed as the factor (the ANOVA estimator "
    "for unbalanced designs).\n")
PER_SEED = ("Per-seed values",
            "Test Acc@30 (%) / MedErr (°) of every run, by seed: the numbers every table "
            "above is computed from.\n")
FLIPS = ("Front/back flips", FLIPS_TEXT)
ANGLES = ("Azimuth or elevation?", ANGLES_TEXT)
MIRRORS = ("Mirror folds", MIRRORS_TEXT)
SELECTIVE = ("Selective prediction", SELECTIVE_TEXT)
FACING = ("Test models under full supervision", FACING_TEXT)
AGAINST = ("Against `{other}`",
           "The cells this sweep shares with sweep `{other}` (equal identity: the same "
           "config and seed, e.g. before and after a change to a method), paired cell by "
           "cell: this sweep's number minus the other's, the 95% t interval over the pairs, "
           "the paired t-test and Holm's adjustment over the arms.\n")
DECODER = (
    "Does the decoder generate conditionally?",
    "On the validation split, at the best state: the reconstruction error of I' decoded "
    "from f_e(I) at the predicted camera, divided by the error with the embedding of "
    "another model's view (identity ratio) or at another view's camera (pose ratio). "
    "About 1: that input is ignored.\n")
PUBLISHED = ("Published ShapeNet numbers (for reference only)",
             "From Mariotti & Bilen (2020). Different data (ShapeNet renders) and scale: not "
             "comparable in absolute terms with these procedural datasets.\n")
TUNING = ("Validation split (this decides the tuning)",
          "The restored best state's validation numbers. Choose the setting from this table "
          "only; the test table below is not used for the choice.\n",
          "The tuning budget of each method: its trials and the label seeds each ran on "
          "(every method gets the same number of runs).\n")
ROUNDS = ("Rounds",
          "The sweep added seeds in rounds (`bench/sweep/rounds.py`): after each, the verdict "
          "engine looked at the runs, and only the arms with a contrast still undecided, and "
          "decidable within the most seeds, got more. Each look tested at α/looks. A contrast "
          "keeps the verdict of the first look that decided it (its pairs say which look): "
          "the later seeds its arms got for other contrasts don't undo it.\n",
          "No round has ended yet.\n")
QUESTIONS = ("Questions",
             "Each verdict below belongs to one declared question of the sweep; its family is "
             "every planned contrast of the question over the whole sweep, whatever part of "
             "it this report shows.\n")
RESULTS = "Results (test split)"
COMPUTE = "Compute"
FIGURES = "Figures"
CELLS_LINE = ("- cells: test-split `mean ± std [95% t interval] (n)` over seeds; Acc@30 in %, "
              "MedErr in degrees (geodesic error of the look-at rotation)")
BOLD_LINE = ("- **bold** (Acc@30 only) = the verdict engine puts that method ahead of every "
             "other method in its setting (Verdicts); no bold = not decided\n")
VALIDATION_WORDS = {"full": "the whole validation split",
                    "budget": "as many labelled validation images as labelled training "
                              "images (`--val-labels budget`)"}
SELECTION_WORDS = {"best": "the checkpoint with the best validation Acc@30 is tested",
                   "last": "no early stopping; the last state is tested (`--select last`)"}
