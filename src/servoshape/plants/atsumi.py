"""``atsumi2022``: the IEEJ 2022 dual-stage HDD benchmark (T. Atsumi), VCM + PZT.

Source: "Benchmark problem for magnetic-head positioning control in HDD", User
manual Ver.1.0 (May 30th, 2022), IEEJ Investigating R&D Committee on
"Precision Servo Technology for High Value-Added Mechatronic System";
plant parameters from T. Atsumi and S. Yabui, IEEE TIE 67(11):9184-9194, 2020.
Numbers re-typed from ``Plant.m`` / ``Function_simulation.m`` /
``Data_RRO.txt`` (macs-lab/HDDBenchmarkProblem f874a25, BSD-3-Clause,
(c) 2022 Takenori Atsumi) and the example controllers from ``utils.py`` of the
Python port (macs-lab/HDDBenchmarkProblem 53f1bf6 / PyHDDBenchmark, MIT,
(c) 2024 Mechatronics, Automation, and Control Systems Laboratory), as
tabulated in ``shared/reference/hdd-models.md`` section 2.  The licence
notices of both are reproduced at the end of this docstring.

Sampling: ``Ts = 1/50400`` s (420 sectors at 7200 rpm), multirate 2 (plant
input period ``Ts/2``), no input delay.

**Units: the plant output is head position in metres** (as in the benchmark,
so the shipped controllers apply unchanged); the track pitch
``extras["track_pitch"] = 5.2697e-8`` m converts to tracks.  The input is the
controller's (dimensionless) command.

* ``variants`` -- the VCM path ``P_cv(s) = Kp_vcm sum kappa_i/(s^2 + 2 zeta_i
  w_i s + w_i^2)``, ``Kp_vcm = 3.7976e7``, 16 modes, rigid body first.
* ``dual_stage.variants`` -- the PZT path, 8 modes, DC gain normalised to 1
  for each temperature, then multiplied by 1, 1.05 or 0.95.
* Nine cases (temperature x PZT gain): LT = VCM w x1.04, zeta x0.8 and PZT
  w x1.06, zeta x0.8; RT nominal; HT = VCM w x0.96, zeta x1.2 and PZT w x0.94,
  zeta x1.2.  Cases 1-3: LT/RT/HT with PZT gain nominal, 4-6 with +5 %, 7-9
  with -5 %.  **Variant 0 is case 2 (RT, nominal)**; then cases 1, 3, 4, ..., 9
  (``extras["case_numbers"]`` holds the benchmark case number of every
  variant, ``variant_labels`` its label).
* Baseline ("Dual: VCM + Micro.") controllers, 4 significant digits as listed
  in the Python port: ``controller`` = C_d,vcm (9 states, at Ts, error in
  metres in), ``input_filter`` = F_m,vcm (24 states, at Ts/2);
  ``dual_stage.controller`` = C_d,pzt (5 states), ``dual_stage.input_filter``
  = F_m,pzt (10 states).  Both paths see the same error ``e = -y + d_RRO``;
  head position ``y_c = y_vcm + y_pzt + d_p``.  Their sample periods are the
  exact ``Ts`` and ``Ts/2`` (the port writes 1.9841e-05 and 9.9206e-06).
  **Close both paths** (:func:`servoshape.loops.atsumi.dual_stage_loop`,
  evaluation :func:`~servoshape.loops.atsumi.evaluate_atsumi`): the
  single-path NSS loop (``sim.closed_loop_cases``) closes only ``controller`` /
  ``input_filter`` on the VCM, which is unstable (pole modulus 1.1135).
* Limits: PZT stroke ``|y_pzt| < 50 nm`` (``limits["pzt_stroke"]``, m).
* Disturbances (``extras``): rotational vibration ``rv_model`` (added to the VCM
  input), the 13 fan-induced modes ``fan_modes`` (added to the head position,
  m), the 420-sample RRO ``rro`` (m, one value per sector, added to the error)
  and the noise recipe ``noise`` (uniform ``rand - 0.5`` at ``Ts/20``,
  ``numpy.random.RandomState(k)`` with k = 1 for RV and 2..14 for the fan
  modes, which reproduces MATLAB's ``rng(k, 'twister')`` streams).

Licence notices
---------------
Atsumi benchmark data: BSD 3-Clause License, Copyright (c) 2022, Takenori
Atsumi.  Redistribution and use in source and binary forms, with or without
modification, are permitted provided that the conditions of the BSD 3-Clause
License are met (retain this copyright notice, this list of conditions and
the disclaimer; do not use the copyright holder's name to endorse products).
THE DATA ARE PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND.

Example controller matrices: MIT License, Copyright (c) 2024 Mechatronics,
Automation, and Control Systems Laboratory.  Permission is hereby granted,
free of charge, to any person obtaining a copy of this software and associated
documentation files (the "Software"), to deal in the Software without
restriction, including without limitation the rights to use, copy, modify,
merge, publish, distribute, sublicense, and/or sell copies of the Software,
and to permit persons to whom the Software is furnished to do so, subject to
the following conditions: The above copyright notice and this permission
notice shall be included in all copies or substantial portions of the
Software.  THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND,
EXPRESS OR IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF
MERCHANTABILITY, FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT.  IN NO
EVENT SHALL THE AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES
OR OTHER LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE,
ARISING FROM, OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER
DEALINGS IN THE SOFTWARE.
"""

from __future__ import annotations

__all__ = [
    "CASES",
    "KP_VCM",
    "PZT_MODES",
    "TRACK_PITCH",
    "TS",
    "VCM_MODES",
    "atsumi_controllers",
    "atsumi_pzt",
    "atsumi_rro",
    "atsumi_rv_model",
    "atsumi_vcm",
]

import math

import numpy as np

from ..errors import ParameterError
from ..lti import ContinuousModel, DiscreteModel, Mode, modal_sum, series
from ._base import DualStage, Plant, TrackFollowing, register_plant

N_SECTORS = 420
RPM = 7200.0
TS = 1.0 / (RPM / 60.0 * N_SECTORS)  # 1.9841e-5 s, Fs = 50.4 kHz
MULTIRATE = 2
TRACK_PITCH = 5.2697e-8  # m (482 kTPI)
PZT_STROKE = 50e-9  # m
KP_VCM = 3.7976e7

# (f Hz, kappa, zeta), Plant.m
VCM_MODES: tuple[tuple[float, float, float], ...] = (
    (0.0, 1.0, 0.0),
    (5300.0, -1.0, 0.02),
    (6100.0, 0.1, 0.04),
    (6500.0, -0.1, 0.02),
    (8050.0, 0.04, 0.01),
    (9600.0, -0.7, 0.03),
    (14800.0, -0.2, 0.01),
    (17400.0, -1.0, 0.02),
    (21000.0, 3.0, 0.02),
    (26000.0, -3.2, 0.012),
    (26600.0, 2.1, 0.007),
    (29000.0, -1.5, 0.01),
    (32200.0, 2.0, 0.03),
    (38300.0, -0.2, 0.01),
    (43300.0, 0.3, 0.01),
    (44800.0, -0.5, 0.01),
)
PZT_MODES: tuple[tuple[float, float, float], ...] = (
    (14800.0, -0.005, 0.025),
    (21500.0, -0.01, 0.03),
    (28000.0, -0.1, 0.05),
    (40200.0, 0.8, 0.008),
    (42050.0, 0.3, 0.008),
    (44400.0, -0.25, 0.01),
    (46500.0, 0.3, 0.02),
    (100000.0, 10.0, 0.3),
)
# temperature -> (VCM freq factor, VCM zeta factor, PZT freq factor, PZT zeta factor)
TEMPERATURES: dict[str, tuple[float, float, float, float]] = {
    "LT": (1.04, 0.8, 1.06, 0.8),
    "RT": (1.0, 1.0, 1.0, 1.0),
    "HT": (0.96, 1.2, 0.94, 1.2),
}
# benchmark case number -> (temperature, PZT gain factor)
CASES: dict[int, tuple[str, float]] = {
    1: ("LT", 1.0),
    2: ("RT", 1.0),
    3: ("HT", 1.0),
    4: ("LT", 1.05),
    5: ("RT", 1.05),
    6: ("HT", 1.05),
    7: ("LT", 0.95),
    8: ("RT", 0.95),
    9: ("HT", 0.95),
}
CASE_ORDER = (2, 1, 3, 4, 5, 6, 7, 8, 9)  # variant order: nominal RT case first

# Rotational vibration (added to the VCM input), Function_simulation.m:
# 3e-10 (s + 2 pi 50)/(s + 2 pi 3) (s^2 + 2*20*w2 s + w2^2)/(s^2 + 2*0.1*w1 s + w1^2)
RV_PARAMS = {
    "gain": 3e-10,
    "zero_hz": 50.0,
    "pole_hz": 3.0,
    "num_freq_hz": 2000.0,
    "num_zeta": 20.0,
    "den_freq_hz": 250.0,
    "den_zeta": 0.1,
}
# Fan-induced vibration (added to head position, m): (f Hz, g, zeta) of g/(s^2 + 2 zeta w s + w^2)
FAN_MODES: tuple[tuple[float, float, float], ...] = (
    (2200.0, 0.6, 0.008),
    (2937.0, 0.3, 0.005),
    (3300.0, 1.0, 0.005),
    (3545.0, 0.5, 0.005),
    (3980.0, 0.3, 0.002),
    (4220.0, 1.0, 0.01),
    (4380.0, 1.0, 0.008),
    (5072.0, 0.5, 0.002),
    (5370.0, 2.0, 0.003),
    (5850.0, 15.0, 0.04),
    (6660.0, 10.0, 0.008),
    (7670.0, 1.5, 0.003),
    (9200.0, 2.5, 0.07),
)
RRO_SCALE = 0.5e-10  # m per Data_RRO.txt unit

# Data_RRO.txt (Atsumi 2022, BSD-3-Clause): 420 values, one per sector
_RRO_TEXT = """
-4.55709422551563 -19.5602395642591 -1.49519230348766 0.612616759835561 -12.5503170189103
-17.8029473714112 16.3746503188784 17.6660555372398 -6.95636604207337 -6.33994573307864
-5.99484970905175 -7.25929235803465 -0.675287527179596 -12.8343547795447 5.68975952765438
5.98851051957816 -1.9075651155266 2.01252950839715 2.97463750042932 8.00574531895243
-6.00175027942318 -12.8937339965986 -13.2565148309249 18.0712023195722 11.2880337047575
17.7114766212223 12.1888716684834 -1.45318979497957 0.380805039861644 9.62237005570511
-20.2136090868152 -18.0890182090493 -1.92835519420504 29.1705451765811 -19.4777626706379
-11.8195076431919 -0.326629607381461 -15.3992738979953 -3.43757505700379 -10.2599616601046
-9.14297580234937 -15.5512177498818 -7.09114829189862 0.978447795221684 -7.36019427032879
-25.5912736717386 -7.68926931239129 -8.91600571152163 10.2042621561876 -3.67496044875145
-15.5363946569418 -7.53823744740589 4.49493495541986 6.91207269533277 8.5620981844126
14.5524442553991 -9.79464075084428 6.73732261703876 3.89729293054557 -5.1626479899584
-9.61237807036702 -2.47813844061122 -1.97518885410056 -1.70488259462153 6.20279456178027
-0.0096534172091074 2.9936036739877 -6.79791760617086 10.4589533677916 0.630535824982197
-6.62540996029129 -7.16094590948819 -5.27325330350008 -16.2205983374948 -7.48177450452729
5.84213166173883 -7.04683489173434 -16.9988942290692 -4.78894630724032 -3.10871850526875
4.10943780440276 3.29030710127915 -1.63957048208642 -5.33951905961295 0.820268436563782
-1.21574105196004 9.75034156553077 10.2788673342741 3.04529027550857 7.07991964081969
0.803199133619381 -3.60675125082527 7.07998706893083 10.4940354824326 -21.2854519970329
20.3047570953314 -8.90249000955648 -4.2164338947615 -8.42880126192607 -5.1788898366492
9.34976938538218 -5.88355284825521 -3.69919496374176 3.01633471019265 8.10439026260353
-0.304419420531321 -11.8637334499529 19.3423996052359 -5.66557543239139 7.72188510803387
9.73343246959813 -14.7589349688504 -4.64628936256105 -12.0578479378014 3.21058504652574
9.45158695803014 7.26765707092374 20.8831242962159 -5.22463834042781 2.36205130220908
-10.1618078092548 -1.82595325546752 -11.2124311036236 3.01535040760233 -4.27372993643492
6.7669254251619 0.772880211458965 0.918576987971039 -3.8246244002247 -5.59615328527337
8.80013178106987 11.8734296084073 6.36084541900182 -10.533320779342 -3.33462775346209
-5.46203757822374 -5.84494469475225 4.02922617636652 3.28227550399555 9.71180226693662
-10.1269747028438 26.0469793095419 -3.12910676690144 -5.19174707440268 -6.83199777087102
2.78236446282547 4.48111028405848 -4.78794461372404 22.7520111861478 -2.15424156158379
5.55551127188739 -23.313354206929 -13.8587271776826 -14.8125120081527 18.3217792021372
13.3127144448061 0.704721013672301 -22.2771787717434 2.55619867196612 1.37340136010935
-3.19232442292968 -9.8146578312646 15.9894200824722 -15.2790731872219 -1.16378341115857
-27.0363599143235 10.5716790438845 11.5159485803298 -8.77196930941673 7.37526092267913
-11.5071399371132 -2.10980771638052 -21.5589876411239 0.074356452701931 18.8443684362953
4.63644518720429 -7.85619164903683 -4.99731139660667 10.7010548102608 12.7237483586779
1.39813583698682 -0.398495765752932 6.7474907622445 -3.96614688480676 1.37025068791259
11.976604721115 -17.9864222520116 8.69014701741681 -5.71298380959991 5.10353525630626
3.91653776099887 13.2265928195426 13.6170399583859 -1.6688511072422 3.53365170074606
18.20873981554 -11.7584859274748 21.9379515370752 -6.29875163593978 -9.4040991088082
3.87962491035415 11.415121847842 6.99618032769058 10.2202042473176 3.80711157007383
-1.08544225151557 -5.53967464092682 -8.21719890990588 2.354074620754 -10.1566236889596
-0.545329985160188 13.6973191213085 -1.35261327635555 13.7569677315913 5.49026297319884
-4.56708535500963 4.59905458366178 3.16631187861105 0.194190128200992 -10.8563277913082
0.585716001288512 8.87924398327199 -7.9448086066919 -1.70987319063097 2.83943564308593
5.72508612069066 1.51541392738944 -8.37794505265908 -3.36009863225617 3.42730241450295
4.77383002719793 -12.4055635964109 -2.25134691583109 15.4059672114664 2.0685480190046
5.69346758713457 -4.57033470274113 -14.546642577049 -12.2776068344406 0.13676676542688
-10.391618430887 8.32703875935201 -7.44324736798072 16.3133064375954 11.4211800184781
27.4133151117323 9.40785339651261 2.05541906272408 21.6973336177383 -1.63631309301234
0.490345728530767 -10.0171878606642 -5.01996484604514 -4.71972285200722 -11.7515643400094
16.2787883651475 4.86282940683322 3.42650087765544 14.3367172260422 0.332609345026087
3.43293494887373 9.52497414401394 7.65250386151547 10.0002971486873 -6.5920500735847
3.15930440173118 2.46814339883767 -4.38646216234317 3.50525072842441 -5.08504268212587
2.5730310688739 -24.2865396533919 -2.77517242484373 9.20552233792118 0.80845073454158
-18.764861518084 -0.292891171446806 -7.86866958016753 -0.411933456648678 12.3976259397645
-10.5282164811668 1.08950266398308 19.3836353148891 14.3486835644179 -17.199651608123
-24.3527997223459 -14.2691932767383 -15.7924841224405 -3.95596673232284 -11.5820853880857
8.70750043744639 -16.369789102925 -2.78829918105489 6.07010472844563 -8.87072370366122
-2.19847185917398 -2.29633517547799 -18.8042564261507 20.0763541882001 14.3012206078299
-3.66620917479794 0.251383654374077 12.1218511051727 -7.06518312253916 1.46751041569037
6.45961316026168 22.3904311627463 -9.15756396793221 9.49127368243649 1.90025361283584
-11.6699630793888 -8.42530009639562 -15.3861133864063 -3.2918779081908 2.20735765855986
-13.126363782946 -4.73957528765566 15.6576334811237 -13.0476585050127 -6.06965090483938
-6.52974469501921 11.5648245022723 14.9831692578599 8.30677501143055 -3.64574165282898
-1.5127358047543 9.09322742968959 -2.00887684577131 13.9209307158378 -9.70443765950031
11.7737417078909 -12.4446937276861 -2.08953577584772 -1.42990381822659 -2.39417325335927
-0.130011987785506 13.5212819418553 -17.7901603504296 7.32094025749721 -6.31850567887557
9.12222105567123 19.6160181091587 2.11231305567259 -8.6642013303134 16.9052391154591
-5.81286670453092 -0.531559081850079 22.5854575648549 4.65585859335257 5.23195291653805
2.28279485534577 -0.750864159504649 -1.6663679516838 10.6348331988816 -1.88767196838721
-3.79108504463992 -8.47753327112442 -6.08271210367215 12.0240216734561 -1.94678024145623
-9.57351344814862 -3.36905835328819 12.3669995720233 4.71856551933959 0.420595260398991
-15.6607899389832 21.3515964387169 1.43212793669673 -21.2501020577803 2.66373004845835
-11.1178413851558 8.84242202167062 1.7970710420784 3.52652682419657 -8.70535573735975
12.9135081837022 0.666578957799622 -6.86088649392271 13.9165773340543 -9.03494529532868
-6.58753882896692 -3.77010311255667 -2.92011539902366 -10.8163975502871 0.576777476095408
-0.648092989681383 -0.295484237163356 -5.20393525223449 4.24375680432884 -5.01800935823751
8.69535942264463 -0.756818508903752 0.244696277152437 7.1698683946403 -8.00854279005889
1.68921159781538 -8.1496123713878 9.84064579366602 9.5541329971288 5.85075376735066
13.8046477566087 -5.93466453233962 9.28665935593387 7.03180698248261 -12.5300343631595
24.4038864188051 0.85213610584847 -22.0008289795387 -6.48570716771722 0.826496808143083
-13.8378125601931 16.3090258613457 -0.479497526351563 -1.79593665770542 -9.35379139482922
1.1008497038425 14.0890133258741 21.5591803553968 8.96405491735604 0.103823829651254
"""

# Example controllers ("Dual: VCM + Micro."), utils.py of the Python port (MIT).
# Blocks: "A" rows, then "B" (column entries on one line), "C", "D".
_CD_PZT = """
A
-0.9378 0.01655 0.0803 0.0885 -0.05877
0 1.124 -0.7196 0.3411 -0.2265
0 0.5 0 0 0
0 0 0 0.5258 -0.3492
0 0 0 0.5 0
B
0.09679 0.3731 0 0.575 0
C
0.4578 0.1285 0.6235 0.6871 -0.4563
D
0.7514
"""

_CD_VCM = """
A
0.3698 -0.1788 0 0.06347 0.07123 0.0108 0.1905 -0.007906 0.3993
0.4453 0.9419 0 0.02063 0.02315 0.003512 0.06192 -0.00257 0.1298
0.01809 0.07891 1 0.0008384 0.0009409 0.0001427 0.002516 -0.0001044 0.005275
0 0 0 -0.9378 0.06619 0.01004 0.177 -0.007347 0.3711
0 0 0 0 1.124 -0.02249 0.1706 -0.00708 0.3576
0 0 0 0 16 0 0 0 0
0 0 0 0 0 0 0.5258 -0.02182 1.102
0 0 0 0 0 0 8 0 0
0 0 0 0 0 0 0 0 0.2038
B
0.004101 0.001333 5.417e-05 -0.0006892 -0.0006641 0 -0.002047 0 0.008734
C
-226.7 -143.1 3.927 62.47 70.11 10.63 187.5 -7.782 393.1
D
4.037
"""

_FM_PZT = """
A
1.088 -0.8294 -0.0265 0.1441 0.1051 0.2489 0.1747 0.24 0.06976 0.09637
1 0 0 0 0 0 0 0 0 0
0 0 0.4113 -0.7649 0.115 0.2725 0.1913 0.2629 0.0764 0.1055
0 0 1 0 0 0 0 0 0 0
0 0 0 0 -0.2773 -0.4853 0.2452 0.337 0.09793 0.1353
0 0 0 0 1 0 0 0 0 0
0 0 0 0 0 0 -0.3191 -0.1653 0.478 0.6604
0 0 0 0 0 0 0.5 0 0 0
0 0 0 0 0 0 0 0 -0.7463 -0.4005
0 0 0 0 0 0 0 0 0.5 0
B
0.08534 0 0.09346 0 0.1198 0 0.5848 0 1.0 0
C
-0.1256 0.2176 -0.04971 0.2704 0.1971 0.4668 0.3277 0.4503 0.1309 0.1808
D
0.1601
"""

# 24 x 24 upper block-Hessenberg: row 2k holds columns 2k..23, row 2k+1 is [.. 1 0 ..]
_FM_VCM = """
A
1.82 -0.9386 -0.01716 0.01955 -0.02081 0.03475 -0.0347 0.07612 -0.0244 0.1173 0.007164 \
0.08666 0.00505 0.04144 0.01156 0.04172 0.04099 0.07872 0.03279 0.04083 0.0405 0.04084 \
0.0389 0.03774
1.739 -0.9803 -0.01046 0.01746 -0.01744 0.03825 -0.01226 0.05892 0.0036 0.04354 0.002537 \
0.02082 0.005811 0.02096 0.0206 0.03956 0.01647 0.02052 0.02035 0.02052 0.01955 0.01897
1.175 -0.9462 -0.03552 0.07791 -0.02498 0.12 0.007333 0.0887 0.005169 0.04242 0.01184 \
0.04271 0.04196 0.08058 0.03356 0.04179 0.04145 0.04181 0.03982 0.03863
0.8875 -0.8972 -0.02607 0.1253 0.007654 0.09259 0.005395 0.04428 0.01236 0.04458 0.0438 \
0.08411 0.03503 0.04362 0.04327 0.04364 0.04157 0.04033
0.4488 -0.6752 0.01826 0.2209 0.01287 0.1057 0.02948 0.1064 0.1045 0.2007 0.08358 0.1041 \
0.1032 0.1041 0.09918 0.09622
-0.0882 -0.8504 0.00686 0.0563 0.01571 0.05668 0.05569 0.1069 0.04454 0.05547 0.05502 \
0.05548 0.05285 0.05127
-0.1566 -0.8472 0.03353 0.121 0.1189 0.2283 0.09507 0.1184 0.1174 0.1184 0.1128 0.1094
-0.4247 -0.8346 0.1276 0.245 0.102 0.1271 0.1261 0.1271 0.1211 0.1175
-0.6766 -0.6694 0.1213 0.1511 0.1499 0.1511 0.144 0.1397
-1.29 -0.7876 0.1644 0.1658 0.1579 0.1532
-1.577 -0.7635 0.1753 0.17
-1.632 -0.7563
B
0.09968 0.05009 0.102 0.1065 0.2541 0.1354 0.289 0.3103 0.3688 0.4047 0.4491 0.5
C
-0.1736 0.1852 -0.06698 0.07632 -0.08124 0.1356 -0.1354 0.2971 -0.09525 0.4577 0.02796 \
0.3382 0.01971 0.1618 0.04514 0.1628 0.16 0.3073 0.128 0.1594 0.1581 0.1594 0.1519 0.1473
D
0.3891
"""


def _parse_blocks(text: str) -> dict[str, np.ndarray]:
    """Parse an ``A``/``B``/``C``/``D`` text block into arrays (rows of numbers)."""
    out: dict[str, list[list[float]]] = {}
    key = ""
    for line in text.strip().splitlines():
        if line.strip() in ("A", "B", "C", "D"):
            key = line.strip()
            out[key] = []
        else:
            out[key].append([float(v) for v in line.split()])
    return {k: np.array(v, dtype=object if k == "A" else float) for k, v in out.items()}


def _ss_from_text(text: str, dt: float, *, hessenberg: bool = False) -> DiscreteModel:
    blocks = _parse_blocks(text)
    rows = list(blocks["A"])
    if hessenberg:
        # even row 2k lists columns 2k..n-1, odd row 2k+1 is e_{2k}; B is zero at odd rows
        n = 2 * len(rows)
        A = np.zeros((n, n))
        for k, r in enumerate(rows):
            A[2 * k, 2 * k :] = r
            A[2 * k + 1, 2 * k] = 1.0
        B = np.zeros((n, 1))
        B[::2, 0] = blocks["B"][0]
    else:
        A = np.array([list(r) for r in rows], dtype=float)
        B = np.asarray(blocks["B"][0], float).reshape(-1, 1)
    C = np.asarray(blocks["C"][0], float).reshape(1, -1)
    D = np.asarray(blocks["D"][0], float).reshape(1, 1)
    return DiscreteModel(A, B, C, D, dt, ("error",), ("command",))


def atsumi_controllers() -> dict[str, DiscreteModel]:
    """The benchmark's example dual-stage controllers (4 significant digits).

    Returns
    -------
    dict
        ``"cd_vcm"`` (9 states) and ``"cd_pzt"`` (5 states) at ``Ts`` (error in
        m in, command out); ``"fm_vcm"`` (24 states) and ``"fm_pzt"`` (10
        states), the multirate filters at ``Ts/2`` between each controller and
        its actuator.

    Examples
    --------
    >>> c = atsumi_controllers()
    >>> [c[k].n_states for k in ("cd_vcm", "cd_pzt", "fm_vcm", "fm_pzt")]
    [9, 5, 24, 10]
    """
    return {
        "cd_vcm": _ss_from_text(_CD_VCM, TS),
        "cd_pzt": _ss_from_text(_CD_PZT, TS),
        "fm_vcm": _ss_from_text(_FM_VCM, TS / MULTIRATE, hessenberg=True),
        "fm_pzt": _ss_from_text(_FM_PZT, TS / MULTIRATE),
    }


def _check_case(case: int) -> tuple[str, float]:
    if case not in CASES:
        msg = f"case must be one of the benchmark cases 1..9; got {case!r}"
        raise ParameterError(msg)
    return CASES[case]


def atsumi_vcm(case: int = 2) -> ContinuousModel:
    """VCM path of one benchmark case, controller units in, head position (m) out.

    Parameters
    ----------
    case : int
        Benchmark case 1..9 (2 = RT, the nominal).

    Examples
    --------
    >>> P = atsumi_vcm(2)
    >>> P.n_states
    32
    >>> h = P.freqresp([1000.0])[0, 0, 0]  # well below the first resonance: ~ Kp/s^2
    >>> round(float(abs(h)) * (2 * math.pi * 1000.0) ** 2 / KP_VCM, 1)
    1.0
    """
    temp, _ = _check_case(case)
    fv, zv, _, _ = TEMPERATURES[temp]
    modes = [Mode(f, z, k).scaled(freq=fv, zeta=zv) for f, k, z in VCM_MODES]
    return modal_sum(KP_VCM, modes, inputs=("u_vcm",), outputs=("y_vcm",))


def atsumi_pzt(case: int = 2) -> ContinuousModel:
    """PZT path of one benchmark case (DC gain 1 times the case's 1, 1.05 or 0.95), m out.

    Examples
    --------
    >>> round(float(atsumi_pzt(5).freqresp([0.0])[0, 0, 0].real), 12)
    1.05
    """
    temp, gain = _check_case(case)
    _, _, fp, zp = TEMPERATURES[temp]
    modes = [Mode(f, z, k).scaled(freq=fp, zeta=zp) for f, k, z in PZT_MODES]
    raw_dc = sum(m.residue / m.omega**2 for m in modes)
    return modal_sum(gain / abs(raw_dc), modes, inputs=("u_pzt",), outputs=("y_pzt",))


def atsumi_rv_model() -> ContinuousModel:
    """Rotational-vibration shaping filter (white noise in, VCM-input disturbance out).

    ``3e-10 (s + 2 pi 50)/(s + 2 pi 3) (s^2 + 2*20*w2 s + w2^2)/(s^2 + 2*0.1*w1 s + w1^2)``
    with ``w2 = 2 pi 2000`` and ``w1 = 2 pi 250``, as a first-order section in
    series with a biproper modal section.

    Examples
    --------
    >>> round(float(atsumi_rv_model().freqresp([0.0])[0, 0, 0].real) / 3e-10, 6)
    1066.666667
    """
    p = RV_PARAMS
    a = 2 * math.pi * p["zero_hz"]
    b = 2 * math.pi * p["pole_hz"]
    m = np.array
    first = ContinuousModel(m([[-b]]), m([[1.0]]), m([[a - b]]), m([[1.0]]))
    w2 = 2 * math.pi * p["num_freq_hz"]
    w1 = 2 * math.pi * p["den_freq_hz"]
    z2, z1 = p["num_zeta"], p["den_zeta"]
    # (s^2 + 2 z2 w2 s + w2^2)/den = 1 + ((2 z2 w2 - 2 z1 w1) s + w2^2 - w1^2)/den
    mode = Mode(p["den_freq_hz"], z1, residue=w2**2 - w1**2, residue_s=2 * z2 * w2 - 2 * z1 * w1)
    sec = modal_sum(1.0, [mode])
    second = ContinuousModel(sec.A, sec.B, sec.C * p["gain"], m([[p["gain"]]]))
    both = series(first, second)
    return ContinuousModel(both.A, both.B, both.C, both.D, 0.0, ("noise",), ("d_f",))


def atsumi_rro() -> np.ndarray:
    """The 420-sector repeatable run-out (m), ``Data_RRO.txt`` times 0.5e-10.

    Examples
    --------
    >>> r = atsumi_rro()
    >>> r.shape, round(float(r.std()) * 1e9, 3)
    ((420,), 0.511)
    """
    vals = np.array(_RRO_TEXT.split(), dtype=float)
    return np.asarray(vals * RRO_SCALE)


def _label(case: int) -> str:
    temp, gain = CASES[case]
    g = "nom" if gain == 1.0 else f"{(gain - 1) * 100:+.0f}%"
    return f"case {case} ({temp}, PZT gain {g})"


@register_plant("atsumi2022")
def _atsumi2022() -> Plant:
    ctrl = atsumi_controllers()
    return Plant(
        name="atsumi2022",
        description="IEEJ 2022 dual-stage HDD benchmark (Atsumi): VCM 16 modes (variants) + "
        "PZT 8 modes (extras), 50.4 kHz, multirate 2, 9 cases, output in m",
        source="T. Atsumi, IEEJ HDD benchmark problem user manual Ver.1.0 (2022), "
        "macs-lab/HDDBenchmarkProblem (BSD-3 / MIT port); shared/reference/hdd-models.md sec. 2",
        dt=TS,
        input_dt=TS / MULTIRATE,
        variants=tuple(atsumi_vcm(c) for c in CASE_ORDER),
        variant_labels=tuple(_label(c) for c in CASE_ORDER),
        units={"input": "controller units", "output": "m"},
        limits={"pzt_stroke": PZT_STROKE},
        controller=ctrl["cd_vcm"],
        input_filter=ctrl["fm_vcm"],
        track_following=TrackFollowing(sectors=N_SECTORS, discard_s=0.1),
        dual_stage=DualStage(
            variants=tuple(atsumi_pzt(c) for c in CASE_ORDER),
            controller=ctrl["cd_pzt"],
            input_filter=ctrl["fm_pzt"],
        ),
        extras={
            "case_numbers": CASE_ORDER,
            "track_pitch": TRACK_PITCH,
            "rv_model": atsumi_rv_model(),
            "rv_params": dict(RV_PARAMS),
            "fan_modes": FAN_MODES,
            "rro": atsumi_rro(),
            "noise": {
                "kind": "uniform rand - 0.5",
                "sim_dt": TS / 20,
                "t_sim": 1.1,
                "t_discard": 0.1,
                "seed_rv": 1,
                "seeds_fan": tuple(range(2, 15)),
            },
            "evaluation": "worst case over the 9 cases of 3 sigma of the continuous head "
            "position y_c (% of track) over 1 s after 0.1 s; max |y_pzt| < 50 nm",
        },
    )
