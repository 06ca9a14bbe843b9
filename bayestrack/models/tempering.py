"""One tempering factor for correlated pixels (issue 13, part 3).

The likelihood treats every pixel as an independent measurement.  Real residuals are
not independent: a body that is not a cylinder, a flying pixel, a misestimated
background make errors that span many neighbouring pixels.  Counting each pixel as a
full measurement overstates the information in an image, and every posterior built
on it (Laplace covariances, count probabilities, particle weights) is overconfident.

Derivation.  Let the residuals ``e_uv`` of the pixels inside a silhouette form a
stationary, separable AR(1) field with lag-1 correlations ``rho_u`` along rows and
``rho_v`` along columns, ``corr(e_uv, e_u'v') = rho_u^|u-u'| rho_v^|v-v'|``.  The
score (gradient of the log-likelihood) is a sum of N per-pixel terms with that
correlation, and the variance of such a sum is, for N large,

    Var(sum) = N s^2 sum_k rho_u^|k| sum_l rho_v^|l|
             = N s^2 (1 + rho_u)/(1 - rho_u) (1 + rho_v)/(1 - rho_v),

N s^2 times the factor for independent pixels: the image carries the information
of ``N_eff = tau N`` independent pixels with

    tau = (1 - rho_u)/(1 + rho_u) * (1 - rho_v)/(1 + rho_v)  in (0, 1].

The Fisher information of the image is thus tau times what the independent-pixel
likelihood claims; tempering the log-likelihood by tau (multiplying every pixel's
weight by it, :attr:`ObservationModel.tempering
<bayestrack.models.ObservationModel.tempering>`) gives a likelihood with the right
curvature, and a Laplace covariance ``(tau H)^-1 = H^-1 / tau``.

:func:`residual_correlation` measures ``rho_u, rho_v`` from residual images,
:func:`tempering_factor` turns them into tau, and :func:`estimate_tempering` does
both for a model, a set of frames and the estimates on them.  :func:`nees_tempering`
is the other route the issue allows, calibration on a simulation whose truth is
known: the tau that makes the mean normalised estimation error squared (NEES) of
2-D positions equal to its expectation, 2.

Shape bias.  Neither tau covers what dominates the errors of a person model that is
not the person's shape (a cylinder against a walking body): a *systematic* depth
error, the same for the whole silhouette in a frame, not noise.  A tau small enough
to cover it (about 3e-5 at 188 x 120) would let the priors overrule the data in
every search, so it cannot temper the likelihood; and no single tau transfers across
image sizes (3e-5 at 188 x 120 is about 5e-6 at 376 x 240), because the Laplace
covariance shrinks as 1 / pixels while a shape bias does not.
:func:`shape_bias_covariance` models it so: a person's error is the
least-squares propagation of one bias shared by its ``N`` pixels, whose
covariance is the Laplace covariance ``C`` times ``N / n_eff``, where ``n_eff`` is the
number of independent pixel measurements the person's image is worth (the ratio of
noise to bias variance); below one because the bias is larger than the noise and
shared.  ``n_eff`` does not depend on the image size; calibrated on realistic
simulation (5 people, 3 cameras; 188 x 120, seeds 0-5, 119 matched people: 50 %
ellipses cover 0.64, 90 % ellipses 0.87; 376 x 240, seeds 6-7, 30 people: 0.67 and
0.87, where a tau fixed at 188 x 120 covers 0.23 and 0.47) it is 0.03.  The errors
are heavier-tailed than a Gaussian (their 90 % radius is 3.5 times the median, a
Gaussian's 1.8), so calibrating the 90 % ellipse over-covers the 50 % one; map
reports the covariance of the next section instead (``MapConfig(view_pixels=None)``
gives this one).

Per view.  Why the tail: it is the people's, not the frames'.  On realistic
simulation (seeds 0-59, 4 frames, 1198 matched people, 300 distinct; map's
estimates, ``benchmarks/bench_coverage.py``) the log of the normalised error squared
(NEES) varies 2.7 against a chi-square's 1.6, and 1.6 of it is between people: some
people's errors are large frame after frame and their covariances do not say so.
Those are the people a view shows only in part.  On seeds 0-29 (6 frames, 898
people) one whose head only one camera's image holds (11 % of them) errs by 4.9 cm
(median) against 1.3 cm for one whose head all three hold, while its single-factor
sd is 3.4 against 2.5 cm (50 % and 90 % coverage 0.25 and 0.64 for them, 0.84 and
0.96 for the others); on seeds 0-59 the share of a person's pixels on an image
border predicts its NEES (Spearman 0.45, per person), and once views are weighed
(below) the share of it other people hide does (-0.20).  The single factor's
ellipses also point the wrong way: elongated 1.9 : 1 in sd, where the errors are
about round (2.1 and 2.4 cm along the minor and major axes).  Neither what the
residual says nor a floor helps: the reduced chi-square of the depth residual over
the silhouette correlates *negatively* with the error (-0.2 to -0.3; the classic
sandwich, the covariance times it, covers 0.53 and 0.77 on held-out seeds 6-11), an
additive isotropic floor fits to zero, and even a scale from the truth's count of
cameras that hold the head leaves 0.43-0.62 and 0.73-0.84 on held-out seeds.

The model that follows: a body departs from the cylinder differently seen from each
side, so each camera's view carries its own shape bias, shared by that view's
``N_c`` pixels and roughly independent of the other views'.  Each view is then worth
``n_eff`` pixels and views add: with ``H_c`` the person's block of camera ``c``'s
Gauss-Newton ``J^T J`` (of the likelihood tempered by tau) and ``P`` the prior's,

    C = (sum_c w_c H_c + P)^-1,   w_c = s_c^b / max(1, tau N_c / n_eff),

(``n_eff`` at the calibration's focal length, see "Image size" below)

where the old factor made the whole image one bias, the information of ``n_eff``
pixels averaged over the views: a person two views pin got the average view's width
in every direction, one only one view constrains in some direction the same.  A view
that shows a part of the person fits the cylinder to that part, and is worth less:
``s_c`` is the share of the person it shows, the share of its outline in that image
off the image border times the share of its pixels no other person hides (over all
cameras), and the power ``b`` is empirical.  :func:`view_covariance` computes it,
:func:`border_outline_fractions` the border shares, and
:meth:`MapEngine.view_information <bayestrack.inference.map_engine.MapEngine.view_information>`
gathers the rest.  Fitted on seeds 0-5 (120 people; the worst of the two coverages'
distances to 0.5 and 0.9, each over its band's half-width, minimised): the optimum
is flat in ``b`` over 5-9 (coverages 0.53-0.55 and 0.88); ``b`` = 6
(:data:`SEEN_EXPONENT`) with its ``n_eff`` 0.037 (:data:`VIEW_PIXELS`).  Held out
(map, 188 x 120, 4 frames a seed; 50 % / 90 % coverage, mean NEES):

    seeds       people  per view            single factor       Laplace
    0-5 (fit)   120     0.53 / 0.88, 2.3    0.78 / 0.94, 1.2    0.00 / 0.00, 4e4
    6-11        120     0.59 / 0.88, 2.2    0.74 / 0.91, 1.6    0.00 / 0.00, 5e4
    12-17       120     0.59 / 0.86, 2.2    0.82 / 0.93, 1.1    0.00 / 0.00, 4e4
    18-29       238     0.52 / 0.89, 2.3    0.79 / 0.92, 1.4    0.00 / 0.00, 5e4
    30-59       600     0.56 / 0.87, 2.3    0.72 / 0.92, 1.4    0.00 / 0.00, 5e4

(at ``b`` = 7.5, the seeds 0-5 optimum, with ``n_eff`` 0.043: 0.57-0.59 and
0.84-0.87 on seeds 6-17).  Six seeds are 30 people whose errors persist over their
frames, so one set's coverage moves by about 0.05-0.09 from sampling alone; pooled,
the model is within both bands (0.56 and 0.87 on the 600 people of seeds 30-59).
The tail is not all gone: the 50 % ellipse still over-covers by about 0.05 when the
90 % one is right (people partly hidden by others are the rest of it).

Image size.  A pixel inside a silhouette tells the depth whatever the resolution,
but a pixel on its edge tells the edge's place to within a pixel's footprint, so the
edge terms of ``H_c / N_c`` grow with the focal length ``f``: with one ``n_eff`` the
ellipses of 376 x 240 images (``f`` 250 px) covered 0.37-0.39 and 0.67-0.72 (seeds
6-17).  A view is therefore worth ``n_eff * VIEW_FOCAL / f`` pixels, ``VIEW_FOCAL``
= 125 px the focal length of the 188 x 120 calibration (:data:`VIEW_FOCAL`; not
fitted, the ratio of the two focal lengths).  At 376 x 240, 4 frames a seed, per
view and single factor, 50 % / 90 % and mean NEES:

    seeds       people  per view            single factor
    6-11        120     0.53 / 0.81, 2.6    0.53 / 0.81, 3.6
    12-17       120     0.62 / 0.87, 3.1    0.68 / 0.87, 2.8
    18-23       120     0.62 / 0.94, 1.8    0.70 / 0.89, 1.7

better than the single factor on the 50 % ellipse but not within both bands at this
size: the interior pixels' share of the information does not grow with ``f``, so
one power of it is a coarse correction (the power is :data:`FOCAL_POWER`, 0.7 since
"Reference noise" below; the figures here are at 1).

Loss.  The constants above were calibrated with the Gaussian loss.  Under the robust
one (map's and batch's, :data:`~bayestrack.inference.map_engine.MAP_MODEL`) a view's
``J^T J`` at the same people is far smaller: an edge row's slope is the residual's
secant over the jump between the person's depth and what lies behind
(:mod:`bayestrack.render.gradient`), and the robust cost of that jump is capped by the
outlier floor, where the Gaussian's grows as its square.  What the image says about
a person's place is still the shape bias's, not the cap's, so at the Gaussian's
``n_eff`` the robust loss's ellipses covered everyone (1.00 / 1.00 on seeds 10-29:
188 x 120, 2-4 frames, the noise not fitted).  A pixel is therefore worth
:data:`ROBUST_PIXEL_WORTH` times more under the robust loss
(:func:`loss_pixels`, in every ``n_eff`` a model with that loss uses: map's
covariances, batch's data weights, the ensemble's factors).  Map's covariance scales
that put the 50 % and the 90 % ellipses at their levels were 0.022 and 0.027 on seeds
10-19 (110 matched people), 0.027 and 0.021 on seeds 20-29; through the command line
(20 frames, the sensor noise fitted, seeds 0-7, 800 matches) 0.015 and 0.016: a
sensor noise fitted larger than ``sigma`` widens the covariances (with the fit off,
0.017), and 20 frames of walking people are fitted better than the first 2-4.  The
worth, 50, is between them; 50 % / 90 % coverage at 42 and 50:

    set                                          people   42           50
    2-4 frames, seeds 10-19                      110      0.51 / 0.87  0.48 / 0.85
    2-4 frames, seeds 20-29                      110      0.48 / 0.93  0.42 / 0.88
    held out: 2-4 frames, seeds 40-51            140      0.56 / 0.92  0.51 / 0.89
    held out: 376 x 240, 2-4 frames, 30-41       139      0.63 / 0.94  0.54 / 0.93
    command line, seeds 0-7                      800      0.63 / 0.94  0.58 / 0.93
    held out: command line, seeds 8-15           800      0.68 / 0.96  0.64 / 0.94
    command line, seeds 0-7, noise not fitted    800      0.61 / 0.96  0.56 / 0.95

(``test_map_ellipses_cover_realistic_errors`` is the held-out 2-4 frame set; the
Gaussian loss's ellipses covered 0.73 / 0.94 on the command line's seeds 0-7.)

Reference noise.  A pixel's weight carries the sensor's noise at its depth (``a + b
z^2`` from :mod:`bayestrack.models.noise_fit`, fitted from the recording by default)
on top of ``sigma``; an oblique camera's far floor pixels, 6-7 m away, weigh a fifth
of what they would at ``sigma``.  What ``n_eff`` measures is a view's shape bias in
units of ``sigma``: the bias is depth the view's pixels share, and its least-squares
propagation ``(J^T W J)^-1 J^T W b`` does not grow with the noise in ``W``, while the
view's ``J^T W J`` shrinks.  A fitted noise thus widened the covariances where the
errors did not grow: through the command line (the noise fitted, 376 x 240, 20
frames, map's estimates; 50 % / 90 % as a t) map's ellipses held 0.62 / 0.95 on
seeds 0-7, 0.67 / 0.96 on 8-15, 0.68 / 0.97 on crowds (8 people, seeds 0-7) and
0.65 / 0.96 on people entering and leaving (seeds 0-7), where the engine path with
the noise not fitted held 0.51 / 0.89.  A view's ``J^T J`` is therefore taken with
every measured pixel at the likelihood's ``sigma`` (:func:`reference_weights`, in
:func:`renderer_view_information`: map, batch, pf and the ensemble's reshaping).
Under the robust loss that is not a rescaling of the ``J^T J`` at the pixels' own
weights: an edge pixel's capped cost does not grow with its weight, so scaling each
view by its pixels' mean weight ratio (1.4-7.8 a view) shrank seed 0's ellipses to
0.17 / 0.64.  Where no sensor noise adds to ``sigma`` nothing changes, and map's
search hands the covariance its own camera blocks as before; with a fitted noise the
blocks are a pass of their own.

The command line's ellipses were then 0.56 / 0.94 (seeds 0-7), 0.60 / 0.94 (8-15)
and 0.62 / 0.95 (crowds): the rest of their width is the image size's, the 2-4 frame
engine path at 376 x 240 having held 0.54 / 0.93 too ("Loss").  A view's
information per pixel is part edge terms, which grow with ``f``, and part interior,
which do not, so a view is worth ``n_eff (VIEW_FOCAL / f)^p`` pixels with ``p``
below 1 (:data:`FOCAL_POWER`).  Chosen on the command line's 5-people seeds 0-23
(2395 matches; the worst of the two coverages' distances to 0.5 and 0.9 over the
band's half-width), mean NEES in brackets:

    p       0-7            8-15           16-23          pooled 0-23
    1       0.56 / 0.94    0.60 / 0.94
    0.7     0.51 / 0.92    0.55 / 0.91    0.43 / 0.87    0.50 / 0.90 (2.0)
    0.55    0.48 / 0.90    0.53 / 0.89    0.41 / 0.84    0.47 / 0.88 (2.3)
    0.5     0.47 / 0.88

(0.55 was first chosen on seeds 0-7 alone; seeds 16-23, simulated later, then held
0.41 / 0.84.  Sets of eight seeds, 40 people whose errors persist over their 20
frames, spread about 0.06 at 50 %: at the views before, seeds 16-23 held 0.55 / 0.93
where 8-15 held 0.67 / 0.96.)  Held out at ``p`` = 0.7:

    set                                   matches   before         now
    5 people, seeds 24-31                 800                      0.48 / 0.91
    crowds (8 people), seeds 0-7          1280      0.68 / 0.97    0.56 / 0.92
    entering and leaving, seeds 0-7       475       0.65 / 0.96    0.53 / 0.93

At 188 x 120 (``f`` = ``VIEW_FOCAL``) the factor is 1, so the engine path's figures
("Loss") stand.  The particle filter prices images about 100 pixels wide (``f`` 62.5
px), where a view is now worth ``2^0.7`` = 1.62 times ``n_eff``, not 2; its own
``n_eff`` is restated to keep what it was calibrated at ("Filtered").

Sampled, not approximated.  A sampler that draws from the posterior tempered by the
same factor (the ensemble engine) does not see the Laplace approximation's width.
The likelihood of a rendered body is rough on the scale of a pixel's footprint: the
curvature at map's mode is that of the pocket the mode sits in, larger than the
curvature of the posterior at the scale of its spread (centimetres), which is what a
sampler explores.  On realistic simulation (5 people, 3 cameras at 188 x 120) the
posterior sampled at ``n_eff`` = 0.03 is about 1.7 times as wide in sd as map's
covariance at the same ``n_eff``: its 90 % ellipses cover 1.00 of the true positions
(mean NEES 0.34-0.44, seeds 0-17), where map's cover 0.87-0.93.  Calibrated on the
sampled posterior's own coverage instead, ``n_eff`` is 0.1
(:data:`SAMPLED_SHAPE_BIAS_PIXELS`): 90 % ellipses 0.90 on seeds 0-5, where it was
chosen, and 0.93 and 0.93 on held-out seeds 6-11 and 12-17 (mean NEES 1.5 on the
latter), 50 % ellipses 0.77-0.87.  On the model's own family (cylinder people), where
the likelihood is smooth and the two widths agree, the sampled sds are then about
``sqrt(0.03 / 0.1)`` = 0.55 of map's single-factor ones.  The sampler tempers each
person's likelihood by one factor (:func:`shape_bias_factor`), and its 50 % ellipses
over-cover.  Two ways of weighing views in the sampler, as map's covariance does ("Per
view"), were measured (seeds 0-5, 30 people, against the single factor's 50 % / 90 %
0.77 / 0.90, 1.4 s a frame, every chain at 200 effective samples) and are not used:

- each camera's pixels of a person tempered by ``1 / view_weights``: with a view's
  ``n_eff`` of 0.02, 0.03, 0.045 and 0.12 the ellipses held 0.90 / 1.00, 0.83 / 0.97,
  0.77 / 0.97 and 0.47 / 0.63, never both bands.  A person whose views keep little
  weight wanders over the flat remains of its likelihood (posterior means 13-29 cm
  from map's estimate, where the single factor's stay within 3 cm);
- one factor a person, the ratio of its views' position information to what the
  view weights keep: ``n_eff`` 0.06 gave 0.63 / 0.90 (0.12: 0.47 / 0.67), but the
  narrower posteriors of well-seen people mix slowly on the rough likelihood, so a
  frame took 3.4 s and chains stopped at the step cap short of 200 samples.

Sampled, then weighed by view.  What the sampler needs weighed is only the spread it
reports, not the posterior it mixes on.  The ensemble engine samples with the one
factor, then maps each person's draws about their mean by
``A = Cv^(1/2) C1^(-1/2)`` (:func:`view_reshaping`), ``Cv`` the person's view
covariance and ``C1`` the single factor's, both from the same Hessian blocks at map's
estimate: where the sampled spread ``S`` is ``k C1`` the reported ``A S A^T`` is
``k Cv``, so what the sampler adds to the Laplace width (``k``, the pixel-rough
likelihood's) stays, and the views are weighed as map weighs them.  No constant is
fitted for it: ``n_eff`` are map's (0.037 a view, 0.03 the single factor) and the
sampler's stays 0.1.  Map's focal-length factor is left out: it corrects the Laplace
curvature of a full-resolution image, which cancels in ``A`` (both covariances have
it), while the sampled spread is that of the sampling level, which the automatic
level keeps about as wide at any resolution (100 pixels then, 200 now) (kept in, the 376 x 240
ellipses covered 0.72-0.73 / 0.97, seeds 6-41).  Measured (one frame a seed, 5
people, 3 cameras, map's count; 50 % / 90 % coverage, mapped against as sampled):

    size        seeds    people  mapped          as sampled
    188 x 120   0-5      30      0.57 / 0.93     0.77 / 0.90
                6-11     30      0.57 / 0.93     0.80 / 0.93
                12-17    30      0.50 / 0.90     0.87 / 0.93
                18-41    119     0.58 / 0.88     0.76 / 0.91
                42-59    90      0.60 / 0.93     0.79 / 0.92
    376 x 240   0-5      30      0.50 / 0.87     0.73 / 0.90
                6-17     60      0.53 / 0.82     0.72 / 0.92
                18-41    120     0.53 / 0.88     0.76 / 0.87
                42-53    60      0.57 / 0.87     0.78 / 0.90

(map's own views on the same frames: 0.43-0.73 / 0.85-1.00; the mapped means are the
sampled ones.)  The 50 % ellipses come into their band, or to its edge (0.60 on
seeds 42-59, where map's own cover 0.62); the 90 % ones stay in theirs but for one
set at 376 x 240 (0.82, map's own 0.85).

Sampled at a finer level.  The figures above sampled cameras at most 100 pixels wide
(level 2 of 376 x 240, level 1 of 188 x 120).  That level's blur moved the means
(0.8 cm from map's estimate, median, 2.2-2.4 cm from the truth against map's
2.0-2.2); the automatic level is now of cameras at most 200 pixels wide (level 1 of
376 x 240, full resolution at 188 x 120), with the same ``n_eff``:

    size        seeds    people  mapped          as sampled    at 100 pixels
    188 x 120   0-17     90      0.62 / 0.92     0.86 / 0.93   0.57 / 0.92
                18-35    89      0.64 / 0.92     0.79 / 0.91   0.60 / 0.89
                36-53    90      0.63 / 0.93
    376 x 240   0-11     60      0.60 / 0.87     0.77 / 0.92   0.47 / 0.83
                18-41    120     0.58 / 0.90     0.77 / 0.88   0.53 / 0.88
                42-53    60      0.63 / 0.88     0.80 / 0.92   0.57 / 0.85

(map's own: 0.60-0.67 / 0.88-0.96.)  The 90 % ellipses are in their band on every
set, the 50 % ones at its edge or above (0.58-0.64), as map's own on these frames.
An ``n_eff`` of 0.125 moved both down together (376 x 240 seeds 18-41: 0.51 / 0.82;
188 x 120 seeds 0-17: 0.60 / 0.89), not into both bands.

Filtered.  The particle filter (``pf``) weighs its particles with the likelihood
raised to a private exponent ``beta`` (a sampling device, see
:mod:`bayestrack.inference.particle`), so the particles' spread says how flat ``beta``
made the likelihood, not how well the data place the person: read as a covariance it
covered 0.75-0.79 and 0.98-0.99 (50 % / 90 %, t reading; realistic simulation, 5
people, 20 frames, 188 x 120, seeds 0-19).  The filter reports instead the covariance
of a Kalman filter run beside the particles: the motion model's prediction (the
filter's own ``F`` and ``Q``) updated each frame with the person's position
information from its views at the particles' mean, :func:`view_covariance`'s inverse
with each view worth :data:`FILTERED_VIEW_PIXELS` (``* VIEW_FOCAL / f``), started
from the births' spread.  It is map's model of the data (per view, the same
``SEEN_EXPONENT``, focal-length factor and, for pf's robust loss,
:data:`ROBUST_PIXEL_WORTH`, :func:`loss_pixels`) and the filter's model of the
motion; only ``n_eff`` is the filter's own, 0.002 at the Gaussian loss against map's
0.037, because the filter's mean is not map's: a frame's ``beta``-tempered weights
move the particles only part of the way to the data, so pf's tracks lag walking
people (median error 3 cm at a birth, 7-8 cm two and three frames later; MOTP
3.5-8.4 cm where map's is 1.0-2.3 cm on the same recordings), and the covariance it
reports must be of those errors.  At map's ``n_eff`` its ellipses held 0.10 / 0.32
(seeds 0-7, mean NEES 30).  Calibrated on seeds 0-7 (798 matched people and frames,
the worst of the two coverages' distances to 0.5 and 0.9 over the band's
half-width minimised), ``n_eff`` is 0.002 (0.1 at the robust loss); held out (50 %
/ 90 %, t reading; ``track --method pf`` and ``evaluate`` for the first column):

    seeds    n     Kalman, views     views alone     views + particles' prediction
    0-7      798   0.54 / 0.86       0.57 / 0.89     0.55 / 0.89
    8-19     1198  0.56 / 0.89       0.61 / 0.90     0.56 / 0.89

(the last two measured on the same tracks, each at its own best ``n_eff``, 0.0026
and 0.0022: the view covariance of the frame alone, without the motion prior, and
combined with the particles' predicted covariance, which carries ``beta``'s width
into the report; about as good, but the first is one filter's covariance, not a
mixture of a model's and a sampling device's).  Sets of four seeds (about 400
people and frames, 20 people) spread 0.46-0.65 at 50 % and 0.88-0.90 at 90 %.
With the views at ``sigma`` and :data:`FOCAL_POWER` ("Reference noise") the two
changes about cancel at the filter's 94 x 60 images: at a focal factor of ``2^0.55``
and ``n_eff`` 0.002 its ellipses held 0.535 / 0.867 on seeds 0-7 and 0.554 / 0.882 on
8-19 (at 0.0025: 0.50 / 0.84 on 0-7).  ``n_eff`` is 0.0018 with the factor
``2^0.7``, the same worth of a view at these images (0.00292 against 0.00293).

Smoothed.  The batch engine's estimates (a sequence's MAP under the temporal prior)
are better than map's per frame (MOTP 0.84-1.89 cm against 1.05-2.35, seeds 0-7
below), while a person's error stays mostly its shape bias, persistent over the
track's frames, so the frames do not add up as independent ones would (the Laplace
covariance of batch's objective under-covered, 0.78-0.88 at 90 %).  Batch reports
map's covariance at its own estimates times :data:`SMOOTHED_VARIANCE_SHARE`.  With
the views at the pixels' own noise (before "Reference noise") a share of 1 covered
0.71 / 0.97 (t reading; ``track --method batch`` at the command line's defaults, 5
people, 20 frames, the noise fitted, 800 matched people and frames per row) and the
share that put both ellipses at their levels on seeds 0-7 was 0.5 (0.53 / 0.87 on
held-out seeds 8-15).  With them at ``sigma`` and :data:`FOCAL_POWER` 0.7, map's
covariance is narrower and the share on seeds 0-7 is 0.7:

    seeds    share 1        0.8            0.7            0.6            0.5
    0-7      0.61 / 0.94    0.53 / 0.92    0.49 / 0.90    0.45 / 0.87    0.40 / 0.82
    8-15     0.60 / 0.93    0.55 / 0.89    0.51 / 0.86    0.47 / 0.84    0.43 / 0.81

(held out: 8-15; sets of four seeds gave 0.47 / 0.83 and 0.54 / 0.89).

Shape: a covariance stands for a Student t.  Every coverage above read a reported
covariance ``C`` as a Gaussian's, and every engine's 50 % ellipses over-covered by
about 0.05-0.14 when its 90 % ones were right: the errors' squared Mahalanobis
distances ``d2 = e^T C^-1 e`` are more peaked and heavier-tailed than chi-square(2)
(walking people, the simulator's default since session 15: median 0.8-1.3 against
1.39, 90 % point 3.9-5.8 against 4.61).  No scale of ``C`` puts both ellipses in their
bands; a shape does.  The factor a person's likelihood is tempered by is itself
uncertain (how far a body departs from the cylinder in a view varies from person to
person and frame to frame, "Per view" above), so let the true covariance of a
person's error be ``s C`` with ``s`` inverse-gamma of mean 1, ``s ~ IG(nu/2,
(nu - 2)/2)``.  Marginal over ``s`` the error is a bivariate Student t with ``nu``
degrees of freedom, scale matrix ``C (nu - 2)/nu`` and covariance ``C`` (what the
engines report keeps its meaning; mean NEES is still 2).  Its ``d2 nu / (2 (nu - 2))``
follows ``F(2, nu)``, whose distribution function is ``1 - (1 + 2x/nu)^(-nu/2)``,
so the level-``q`` region is

    d2 <= (nu - 2) ((1 - q)^(-2/nu) - 1),

-2 log(1 - q) as ``nu`` grows (the Gaussian's).  At ``nu`` = 5 the 50 % radius^2 is
0.96 (Gaussian 1.39) and the 90 % one 4.54 (4.61): the 90 % ellipses, on which the
``n_eff`` above were calibrated, hardly move, the 50 % ones shrink by 17 % in radius.
:func:`credible_radius2` is this one definition; coverage (:func:`ellipse_coverage
<bayestrack.eval.ellipse_coverage>`), the drawn ellipses (:func:`credible_ellipse
<bayestrack.inference.ensemble.credible_ellipse>`, the plots and the animation) and
``evaluate`` all read covariances through it.  ``nu`` (:data:`POSITION_DOF`) was
chosen on map's and the ensemble's estimates of the walking-start recordings (5
people, 3 cameras; 4 frames at 376 x 240, seeds 0-11, 240 matched people; one frame
at 188 x 120, seeds 0-23, 120), as the ``nu`` whose 50 % coverages are nearest 0.5
on all four sets (90 % as good as unchanged: 0.85, 0.83, 0.88, 0.94 at ``nu`` = 5,
the Gaussian's 0.85, 0.83, 0.88, 0.95), Gaussian against t:

    nu          map 376    ensemble 376   map 188    ensemble 188
    Gaussian    0.60       0.59           0.64       0.64
    10          0.56       0.57           0.60       0.62
    6           0.53       0.55           0.55       0.57
    5           0.52       0.52           0.54       0.51
    4           0.47       0.47           0.51       0.46

(maximum likelihood of ``nu`` with ``C`` fixed gives 4 on each set, flat to 6).
``nu`` = 5 means the person's variance factor ``s`` has a relative sd of
``sqrt(2/(nu - 4))`` = 1.4: on realistic data a person's NEES varies by that much
between people (log NEES 2.7 against a chi-square's 1.6, "Per view").
"""
from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["residual_correlation", "tempering_factor", "estimate_tempering",
           "nees_tempering", "shape_bias_factor", "shape_bias_covariance",
           "border_outline_fractions", "view_weights", "view_covariance",
           "reference_weights", "at_reference_weights",
           "view_reshaping", "renderer_view_information",
           "SHAPE_BIAS_PIXELS", "SAMPLED_SHAPE_BIAS_PIXELS", "VIEW_PIXELS",
           "SEEN_EXPONENT", "VIEW_FOCAL", "FOCAL_POWER", "credible_radius2", "POSITION_DOF",
           "ROBUST_PIXEL_WORTH", "loss_pixels", "camera_view_pixels", "covariance_reshaping",
           "FILTERED_VIEW_PIXELS",
           "SMOOTHED_VARIANCE_SHARE"]

#: ``n_eff`` of :func:`shape_bias_covariance` calibrated on realistic simulation
#: (module notes).
SHAPE_BIAS_PIXELS = 0.03

#: ``n_eff`` of a posterior sampled with the shape-bias tempering (the ensemble
#: engine), calibrated on the sampled posterior's own coverage on realistic
#: simulation (module notes: "Sampled, not approximated").
SAMPLED_SHAPE_BIAS_PIXELS = 0.1

#: ``n_eff`` of one camera's view of a person in :func:`view_covariance`, calibrated
#: on realistic simulation (module notes: "Per view").
VIEW_PIXELS = 0.037

#: ``n_eff`` of one camera's view of a person in the particle filter's reported
#: covariance (module notes: "Filtered"), at the focal length :data:`VIEW_FOCAL` and
#: the Gaussian loss (pf's robust one makes it :data:`ROBUST_PIXEL_WORTH` times this).
FILTERED_VIEW_PIXELS = 0.0018

#: The power of the seen share of a person in :func:`view_weights` (module notes).
SEEN_EXPONENT = 6.0

#: The focal length (pixels) at which a view is worth :data:`VIEW_PIXELS`; at focal
#: length ``f`` it is worth ``VIEW_PIXELS * VIEW_FOCAL / f`` (module notes): the
#: focal length of the 188 x 120 simulations the constants were calibrated on.
VIEW_FOCAL = 125.0

#: The power of ``VIEW_FOCAL / f`` in a view's ``n_eff`` at focal length ``f``,
#: calibrated on realistic simulation through the command line (module notes:
#: "Reference noise").
FOCAL_POWER = 0.7


#: How many times more pixels a view (or a person's image) is worth under the robust
#: loss than the ``n_eff`` constants above, which were calibrated with the Gaussian
#: loss (module notes: "Loss"; :func:`loss_pixels`).
ROBUST_PIXEL_WORTH = 50.0


#: The share of map's position covariance (at its own estimates) the batch engine
#: reports: its temporal prior leaves a track's errors smaller than map's, calibrated
#: on realistic simulation (module notes: "Smoothed").
SMOOTHED_VARIANCE_SHARE = 0.7

#: Degrees of freedom of the Student t a reported position covariance stands for
#: (module notes: "Shape"); ``inf`` reads covariances as Gaussians'.
POSITION_DOF = 5.0


def loss_pixels(effective_pixels, loss: str):
    """``n_eff`` (one of the constants above, or a user's, calibrated with the Gaussian
    loss) for a likelihood with ``loss``: times :data:`ROBUST_PIXEL_WORTH` for the
    robust one (module notes: "Loss"), as it is for the Gaussian; None stays None.

    Parameters
    ----------
    effective_pixels : float or array_like or None
        ``n_eff`` at the Gaussian loss.
    loss : {"gaussian", "robust"}
        The likelihood's loss (:attr:`ObservationModel.loss
        <bayestrack.models.ObservationModel.loss>`).

    Returns
    -------
    float or numpy.ndarray or None
        ``n_eff`` at ``loss``.
    """
    if effective_pixels is None or loss != "robust":
        return effective_pixels
    return np.multiply(effective_pixels, ROBUST_PIXEL_WORTH)


def camera_view_pixels(view_pixels: float, loss: str, cameras) -> np.ndarray:
    """Each camera's ``n_eff`` of one view of a person for :func:`view_covariance`:
    ``view_pixels`` (calibrated with the Gaussian loss at the focal length
    :data:`VIEW_FOCAL`) at ``loss`` (:func:`loss_pixels`) and at each camera's focal
    length ``f``, times ``(VIEW_FOCAL / f)^FOCAL_POWER`` (a silhouette edge's
    information per pixel grows with the focal length, its interior's does not;
    module notes: "Image size", "Reference noise").

    Parameters
    ----------
    view_pixels : float
        ``n_eff`` of a view at the Gaussian loss and :data:`VIEW_FOCAL`.
    loss : {"gaussian", "robust"}
        The likelihood's loss.
    cameras : sequence of bayestrack.geometry.Camera
        The cameras whose images the likelihood is priced on.

    Returns
    -------
    numpy.ndarray
        (cameras,) each view's ``n_eff``.
    """
    focal = np.array([cam.K[0, 0] for cam in cameras])
    return loss_pixels(view_pixels, loss) * (VIEW_FOCAL / focal) ** FOCAL_POWER


def credible_radius2(level: float, dof: float = POSITION_DOF) -> float:
    """Squared Mahalanobis radius ``r2`` of the level-``q`` credible region of a 2-D
    position whose reported covariance is ``C``: the region is ``{e : e^T C^-1 e <=
    r2}``.  The position is read as a bivariate Student t of ``dof`` degrees of
    freedom and covariance ``C`` (module notes: "Shape"), ``r2 = (dof - 2)((1 -
    q)^(-2/dof) - 1)``; ``dof = inf`` gives the Gaussian's ``-2 log(1 - q)``.

    Parameters
    ----------
    level : float
        Probability of the region, in (0, 1).
    dof : float, optional
        Degrees of freedom, more than 2 (a t of fewer has no covariance).

    Returns
    -------
    float
        The squared radius, in units of the covariance.
    """
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    if not dof > 2:
        raise ValueError(f"dof must be more than 2 (a t of fewer has no covariance), "
                         f"got {dof!r}")
    if np.isinf(dof):
        return float(-2.0 * np.log1p(-level))
    return float((dof - 2.0) * np.expm1(-2.0 / dof * np.log1p(-level)))


def residual_correlation(residuals, masks) -> tuple[float, float]:
    """Pooled lag-1 correlation of residual images along rows and along columns.

    Parameters
    ----------
    residuals : sequence of np.ndarray
        (H, W) residual images (observed minus synthetic depth).
    masks : sequence of np.ndarray
        (H, W) booleans: the pixels to use (inside silhouettes, measured).  A pair of
        neighbours counts only when both are in the mask.

    Returns
    -------
    (rho_u, rho_v) : tuple of float
        Correlations between horizontal and between vertical neighbours, each
        clipped to [0, 0.999] (negative correlation would claim more information than
        independent pixels; the model does not take it).
    """
    sums = np.zeros((2, 5))  # per axis: n, sum x, sum y, sum x^2 + y^2, sum xy
    for e, m in zip(residuals, masks):
        e = np.asarray(e, dtype=np.float64)
        m = np.asarray(m, dtype=bool) & np.isfinite(e)
        for k, (x, y, ok) in enumerate(((e[:, :-1], e[:, 1:], m[:, :-1] & m[:, 1:]),
                                        (e[:-1], e[1:], m[:-1] & m[1:]))):
            xs, ys = x[ok], y[ok]
            sums[k] += (len(xs), xs.sum(), ys.sum(), (xs * xs).sum() + (ys * ys).sum(),
                        (xs * ys).sum())
    out = []
    for n, sx, sy, sq, sxy in sums:
        if n < 10:
            out.append(0.0)
            continue
        mean = (sx + sy) / (2 * n)
        var = sq / (2 * n) - mean ** 2
        cov = sxy / n - mean ** 2
        out.append(float(np.clip(cov / var, 0.0, 0.999)) if var > 0 else 0.0)
    return out[0], out[1]


def tempering_factor(rho_u: float, rho_v: float) -> float:
    """``tau = (1 - rho_u)/(1 + rho_u) (1 - rho_v)/(1 + rho_v)`` (see the module
    notes).

    Parameters
    ----------
    rho_u, rho_v : float
        Lag-one residual correlations along image rows and columns.

    Returns
    -------
    float
        tau.
    """
    return float((1 - rho_u) / (1 + rho_u) * (1 - rho_v) / (1 + rho_v))


def estimate_tempering(model, frames, estimates) -> tuple[float, tuple[float, float]]:
    """tau of a scene model from the residuals of estimates on its frames.

    Parameters
    ----------
    model : SceneModel
    frames : sequence
        Frame indices of the model's recording or prepared observations.
    estimates : sequence of np.ndarray
        (n, 2) positions estimated on each frame (a MAP fit).

    Returns
    -------
    (tau, (rho_u, rho_v))
        The residuals used are those of the measured pixels the synthetic people
        cover, where the person model's errors are.
    """
    residuals, masks = [], []
    for frame, X in zip(frames, estimates):
        obs = model.frame(frame)
        X = np.asarray(X, dtype=np.float64).reshape(-1, 2)
        r = model.renderer(obs, capacity=max(len(X), model.prior.max_people))
        r.set_people(X)
        e = obs.obs - r.depth
        inside = (r.ids >= 0) & (obs.weight > 0)
        residuals += model.pack.split(e)
        masks += model.pack.split(inside)
    rho = residual_correlation(residuals, masks)
    return tempering_factor(*rho), rho


def nees_tempering(errors: np.ndarray, covariances: np.ndarray) -> float:
    """The tau that calibrates Laplace covariances on a simulation: with covariances
    ``C / tau`` the mean NEES ``e^T (C / tau)^-1 e`` of 2-D errors is 2.

    Parameters
    ----------
    errors : np.ndarray
        (n, 2) estimate minus truth.
    covariances : np.ndarray
        (n, 2, 2) untempered covariances ``C``.

    Returns
    -------
    float
        tau in (0, 1].
    """
    e = np.asarray(errors, float).reshape(-1, 2)
    C = np.asarray(covariances, float).reshape(-1, 2, 2)
    d2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
    return float(min(1.0, 2.0 / np.mean(d2)))


def shape_bias_factor(pixels, effective_pixels: float | None = SHAPE_BIAS_PIXELS,
                      tempering: float = 1.0) -> np.ndarray:
    """How many times the likelihood overstates the information in each person's
    image: ``max(1, tau N / n_eff)`` (module notes).  A Laplace covariance times it is
    :func:`shape_bias_covariance`; a data term divided by it is worth what the image
    is (the batch engine weighs each frame's likelihood so, see
    :mod:`bayestrack.inference.batch`).

    Parameters
    ----------
    pixels : array_like
        (n,) measured pixels each person's model covers.
    effective_pixels : float or None
        ``n_eff``; None gives ones (the independent-pixel likelihood taken as it is).
    tempering : float
        The likelihood's tempering tau.

    Returns
    -------
    np.ndarray
        (n,) factors, each at least 1.
    """
    pixels = np.asarray(pixels, float)
    if effective_pixels is None:
        return np.ones_like(pixels)
    if not effective_pixels > 0:
        raise ValueError("effective_pixels must be positive or None")
    return np.maximum(1.0, tempering * pixels / effective_pixels)


def shape_bias_covariance(covariances: np.ndarray, pixels: np.ndarray,
                          effective_pixels: float | None = SHAPE_BIAS_PIXELS,
                          tempering: float = 1.0) -> np.ndarray:
    """Laplace covariances widened for a shared shape bias (module notes).

    Parameters
    ----------
    covariances : np.ndarray
        (n, d, d) Laplace covariances of n people (from the likelihood tempered by
        ``tempering``).
    pixels : np.ndarray
        (n,) measured pixels each person's model covers.
    effective_pixels : float or None
        ``n_eff``, the independent measurements one person's image is worth; None
        returns ``covariances`` unchanged (the plain Laplace approximation).
    tempering : float
        The likelihood's tempering tau: a pixel counted ``tau`` times, so the
        person's image held ``tau N`` pixels' worth of information.

    Returns
    -------
    np.ndarray
        (n, d, d): ``C max(1, tau N / n_eff)``, never narrower than ``C``.
    """
    C = np.asarray(covariances, dtype=float)
    if effective_pixels is None:
        return C
    factor = shape_bias_factor(pixels, effective_pixels, tempering)
    return C * factor.reshape(-1, *([1] * (C.ndim - 1)))


def border_outline_fractions(id_images, n: int) -> np.ndarray:
    """The share of each person's outline that lies on the image border, per camera.

    A pixel of person ``k`` is on its outline when one of its four neighbours is not
    ``k`` or lies outside the image; of those, the ones in the image's outermost rows
    and columns are where the image, not the person, ends the silhouette.

    Parameters
    ----------
    id_images : sequence of np.ndarray
        Per camera the (H, W) image of the person drawn at each pixel (-1: nobody).
    n : int
        Number of people (ids ``0 .. n-1``).

    Returns
    -------
    np.ndarray
        (n, cameras) fractions in [0, 1]; 0 where a camera does not see the person.
    """
    out = np.zeros((n, len(id_images)))
    outline = np.zeros(n, dtype=np.int64)
    border = np.zeros(n, dtype=np.int64)
    for c, ids in enumerate(id_images):
        _outline_counts(np.ascontiguousarray(ids), outline, border)
        out[:, c] = np.where(outline > 0, border / np.maximum(outline, 1), 0.0)
    return out


@njit(cache=True)
def _outline_counts(ids, outline, border):
    """Per person ``k < len(outline)``, the pixels of the (H, W) id image ``ids`` on
    its outline (a 4-neighbour not ``k``, or outside the image) into ``outline[k]``,
    those of them in the outermost rows and columns into ``border[k]``: one pass over
    the image (a frame's covariances ask for this every frame)."""
    outline[:] = 0
    border[:] = 0
    H, W = ids.shape
    n = outline.shape[0]
    for v in range(H):
        for u in range(W):
            k = ids[v, u]
            if k < 0 or k >= n:
                continue
            ring = u == 0 or v == 0 or u == W - 1 or v == H - 1
            if ring:
                outline[k] += 1
                border[k] += 1
            elif ids[v, u - 1] != k or ids[v, u + 1] != k or ids[v - 1, u] != k \
                    or ids[v + 1, u] != k:
                outline[k] += 1


def view_weights(pixels, seen, effective_pixels=VIEW_PIXELS,
                 tempering: float = 1.0, exponent: float = SEEN_EXPONENT) -> np.ndarray:
    """How much of each camera's information on each person the reported covariance
    keeps: ``seen^exponent / max(1, tau N / n_eff)`` (module notes, "Per view").

    Parameters
    ----------
    pixels : array_like
        (n, cameras) measured pixels ``N`` each person's model covers in each camera.
    seen : array_like
        (n, cameras) the share of the person the view shows, in [0, 1].
    effective_pixels : float or array_like
        ``n_eff`` of one view, or (cameras,) one per camera.
    tempering : float
        The likelihood's tempering tau.
    exponent : float
        The power of ``seen``.

    Returns
    -------
    np.ndarray
        (n, cameras) weights in [0, 1].
    """
    effective_pixels = np.asarray(effective_pixels, float)
    if not np.all(effective_pixels > 0):
        raise ValueError("effective_pixels must be positive")
    pixels = np.asarray(pixels, float)
    seen = np.clip(np.asarray(seen, float), 0.0, 1.0)
    return seen ** exponent / np.maximum(1.0, tempering * pixels / effective_pixels)


def view_covariance(view_hessians, prior_hessians, pixels, seen,
                    effective_pixels=VIEW_PIXELS, tempering: float = 1.0,
                    exponent: float = SEEN_EXPONENT, damping: float = 1e-6) -> np.ndarray:
    """Each person's covariance from its views, each worth ``n_eff`` pixels at most
    and less the less of the person it shows (module notes, "Per view").

    Parameters
    ----------
    view_hessians : array_like
        (cameras, n, d, d) each person's block of the Gauss-Newton ``J^T J`` of each
        camera's pixels (of the likelihood tempered by ``tempering``).
    prior_hessians : array_like
        (n, d, d) each person's block of the prior's.
    pixels, seen : array_like
        (n, cameras), as :func:`view_weights` takes them.
    effective_pixels : float or array_like
        As :func:`view_weights` takes it.
    tempering, exponent : float
        As :func:`view_weights` takes them.
    damping : float
        Relative damping of the inverse, as
        :func:`~bayestrack.inference.dogleg.solve_normal`'s.

    Returns
    -------
    np.ndarray
        (n, d, d) covariances.
    """
    Hv = np.asarray(view_hessians, float)
    P = np.asarray(prior_hessians, float)
    w = view_weights(pixels, seen, effective_pixels, tempering, exponent)
    return _damped_inverse(np.einsum("nc,cnij->nij", w, Hv) + P, damping)


def _damped_inverse(info: np.ndarray, damping: float) -> np.ndarray:
    """The symmetric inverse of each (n, d, d) information matrix, damped relative to
    its mean diagonal (as :func:`~bayestrack.inference.dogleg.solve_normal` damps)."""
    d = info.shape[-1]
    diag = np.abs(np.einsum("nii->n", info)) / max(d, 1)
    lam = damping * np.maximum(diag, 1e-12) + 1e-12
    cov = np.linalg.inv(info + lam[:, None, None] * np.eye(d))
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def _sqrt_psd(C: np.ndarray) -> np.ndarray:
    """The symmetric square root of each (.., d, d) positive semi-definite matrix."""
    w, V = np.linalg.eigh(0.5 * (C + np.swapaxes(C, -1, -2)))
    return (V * np.sqrt(np.maximum(w, 0.0))[..., None, :]) @ np.swapaxes(V, -1, -2)


def view_reshaping(view_hessians, prior_hessians, pixels, seen,
                   effective_pixels=VIEW_PIXELS, single_pixels: float = SHAPE_BIAS_PIXELS,
                   tempering: float = 1.0, exponent: float = SEEN_EXPONENT,
                   damping: float = 1e-6, coordinates: int | None = None) -> np.ndarray:
    """Per person, the linear map ``A`` that turns a spread sampled with one
    shape-bias factor into one whose views are weighed as :func:`view_covariance`
    weighs them (module notes, "Sampled, then weighed by view").

    ``A = Cv^(1/2) C1^(-1/2)`` with ``Cv`` the person's :func:`view_covariance` and
    ``C1`` the single factor's covariance of the same Hessian blocks
    (``(sum_c H_c + P)^-1`` widened by :func:`shape_bias_factor` of the person's pixels
    with ``single_pixels``): a draw ``x`` about the posterior mean ``m`` becomes
    ``m + A (x - m)``, and a sampled covariance ``S`` becomes ``A S A^T``, which is
    ``k Cv`` where ``S`` is ``k C1``.  Both covariances are built from the same
    Hessians, so the curvature of the full-resolution image cancels in ``A``, and
    ``effective_pixels`` is taken as it is, without map's focal-length factor.

    Parameters
    ----------
    view_hessians, prior_hessians, pixels, seen
        As :func:`view_covariance` takes them.
    effective_pixels : float or array_like
        ``n_eff`` of one view (or one per camera).
    single_pixels : float
        ``n_eff`` of the single factor.
    tempering : float
        The likelihood's tempering tau.
    exponent : float
        The power of ``seen``.
    damping : float
        Relative damping of the inverses.
    coordinates : int or None
        Map the marginal of the first this many coordinates (2: the positions of
        states with heights); None: all ``d``.

    Returns
    -------
    np.ndarray
        (n, k, k) maps, ``k`` = ``coordinates`` or ``d``.
    """
    Hv = np.asarray(view_hessians, float)
    P = np.asarray(prior_hessians, float)
    pixels = np.asarray(pixels, float)
    Cv = view_covariance(Hv, P, pixels, seen, effective_pixels, tempering, exponent, damping)
    C1 = shape_bias_covariance(_damped_inverse(Hv.sum(axis=0) + P, damping),
                               pixels.sum(axis=1), single_pixels, tempering)
    k = Cv.shape[-1] if coordinates is None else coordinates
    return covariance_reshaping(Cv[:, :k, :k], C1[:, :k, :k])


def covariance_reshaping(target: np.ndarray, sampled: np.ndarray) -> np.ndarray:
    """Per person, the linear map ``A = T^(1/2) S^(-1/2)`` that turns a spread of
    covariance ``k S`` into one of ``k T``: a draw ``x`` about its mean ``m`` becomes
    ``m + A (x - m)`` (what :func:`view_reshaping` builds; the ensemble maps its draws'
    own covariance onto map's with it on the robust loss, where it samples another
    likelihood than the one map's covariance is of).

    Parameters
    ----------
    target : np.ndarray
        (n, k, k) the covariances the spread is to take, ``T``.
    sampled : np.ndarray
        (n, k, k) the covariances the spread was sampled about, ``S``; a direction it
        has no spread in (a chain that never moved) is taken to have 1e-12 (a micron
        squared), so that it maps to almost none instead of raising.

    Returns
    -------
    np.ndarray
        (n, k, k) maps.
    """
    sampled = np.asarray(sampled, float)
    floor = 1e-12 * np.eye(sampled.shape[-1])
    return _sqrt_psd(np.asarray(target, float)) @ np.linalg.inv(_sqrt_psd(sampled + floor))


def reference_weights(observation_model, weight: np.ndarray) -> np.ndarray:
    """The likelihood weights of the pixels ``weight`` measures (> 0) with their noise at
    the likelihood's ``sigma`` alone, ``tempering / sigma^2``, whatever sensor noise
    ``weight`` carries (module notes: "Reference noise"); 0 where ``weight`` is 0.

    Parameters
    ----------
    observation_model : bayestrack.models.ObservationModel
        The likelihood.
    weight : numpy.ndarray
        (P,) per-pixel weights (:attr:`Observation.weight
        <bayestrack.models.Observation.weight>`).

    Returns
    -------
    numpy.ndarray
        (P,) weights.
    """
    return np.where(np.asarray(weight) > 0,
                    observation_model.tempering / observation_model.sigma ** 2, 0.0)


def at_reference_weights(observation_model, weight: np.ndarray) -> bool:
    """Whether every measured pixel of ``weight`` already weighs as at the likelihood's
    ``sigma`` alone (:func:`reference_weights`): no sensor noise is in the weights, so
    ``J^T J`` at them is the one a view's information is counted with.

    Parameters
    ----------
    observation_model : bayestrack.models.ObservationModel
        The likelihood.
    weight : numpy.ndarray
        (P,) per-pixel weights.

    Returns
    -------
    bool
        True where ``weight`` is its :func:`reference_weights`.
    """
    return bool(np.array_equal(reference_weights(observation_model, weight), weight))


def renderer_view_information(model, renderer, X: np.ndarray, slots=None, views=None):
    """What :func:`view_covariance` needs for the people ``X`` the renderer holds:
    each camera's Hessian blocks, the prior's, the pixels and the seen shares (module
    notes, "Per view"), gathered as :meth:`MapEngine.view_information
    <bayestrack.inference.map_engine.MapEngine.view_information>` gathers them for map
    (without map's reuse of its search's Hessians).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The scene model the renderer is of (its pack and prior).
    renderer : bayestrack.render.SceneRenderer
        A renderer whose committed configuration is ``X`` in ``slots`` and nobody
        else, with the frame's observation.
    X : np.ndarray
        (n, 2) positions, or (n, 3) with heights (then the Hessians have a height
        column, and a covariance of them is marginal over the height).
    slots : array_like of int, optional
        (n,) the renderer's slot of each person (default ``0..n-1``); the active
        slots must be these.
    views : array_like, optional
        (cameras, n, d, d) the camera blocks when the caller has them at ``X``
        already (map's search keeps its own), used where the renderer's weights are
        the :func:`reference_weights`; computed from the renderer otherwise.

    Returns
    -------
    views : np.ndarray
        (cameras, n, d, d) each person's block of each camera's ``J^T J``, at the
        :func:`reference_weights`.
    prior : np.ndarray
        (n, d, d) each person's block of the prior's.
    pixels : np.ndarray
        (n, cameras) measured pixels each person's model covers per camera.
    seen : np.ndarray
        (n, cameras) the share of its pixels no other person hides (over all
        cameras) times the share of its outline off that image's border.
    """
    from bayestrack.models.jacobian import camera_normal_equations, prior_normal_equations

    X = np.asarray(X, float)
    n = len(X)
    d = X.shape[1] if X.ndim == 2 and X.shape[1] == 3 else 2
    cams = len(model.pack.cameras)
    if not n:
        return (np.zeros((cams, 0, d, d)), np.zeros((0, d, d)), np.zeros((0, cams)),
                np.zeros((0, cams)))
    slots = np.arange(n) if slots is None else np.asarray(slots, dtype=np.int64)
    active = np.flatnonzero(renderer.active)
    if len(active) != n or not np.array_equal(np.sort(slots), active):
        raise ValueError("the renderer's active slots must be the people's")
    # camera_normal_equations orders the active slots by number
    rank = np.searchsorted(active, slots)
    blocks = np.arange(d)[None, :] + d * rank[:, None]
    # the pixels each person would cover were it on its own, without rendering it alone
    alone = renderer.drawn_alone_pixels()[:, slots].sum(axis=0)
    om = model.observation_model
    if views is None or not at_reference_weights(om, renderer.weight):
        # one pass, split by camera
        H, _ = camera_normal_equations(renderer, heights=d == 3,
                                       weight=reference_weights(om, renderer.weight))
        views = H[:, blocks[:, :, None], blocks[:, None, :]]
    # C order, as view_covariance's einsum sums in the order the layout gives
    views = np.ascontiguousarray(views)
    pixels = np.ascontiguousarray(renderer.owned_pixels()[:, slots].T, dtype=np.float64)
    own = np.arange(d)[None, :] + d * np.arange(n)[:, None]  # X's order
    P = prior_normal_equations(model, X if d == 3 else X.reshape(-1, 2))[0]
    prior = P[own[:, :, None], own[:, None, :]]
    unhidden = np.minimum(1.0, pixels.sum(axis=1) / np.maximum(alone, 1.0))
    border = border_outline_fractions(model.pack.split(renderer.ids), int(slots.max()) + 1)
    seen = unhidden[:, None] * (1.0 - border[slots])
    return views, prior, pixels, seen
