"""The flexible cable pendulum as an Exudyn model (ANCFCable2D), shared by the benchmarks that
compare against it: pinned at x = 0, horizontal, under gravity -y."""
from __future__ import annotations


def exudyn_pendulum(nel: int, *, L: float, A: float, I: float, rho: float, E: float, g: float):
    """``(SC, mbs, nodes)``: the assembled system container, system and node numbers."""
    import exudyn as exu
    from exudyn.itemInterface import (
        CoordinateConstraint,
        LoadMassProportional,
        MarkerBodyMass,
        MarkerNodeCoordinate,
        NodePoint2DSlope1,
        NodePointGround,
        ObjectANCFCable2D,
    )
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    le = L / nel
    nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[i * le, 0.0, 1.0, 0.0]))
             for i in range(nel + 1)]
    for i in range(nel):
        b = mbs.AddObject(ObjectANCFCable2D(length=le, massPerLength=rho * A, bendingStiffness=E * I,
                                            axialStiffness=E * A, nodeNumbers=[nodes[i], nodes[i + 1]]))
        mm = mbs.AddMarker(MarkerBodyMass(bodyNumber=b))
        mbs.AddLoad(LoadMassProportional(markerNumber=mm, loadVector=[0.0, -g, 0.0]))
    ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
    gm = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    for c in range(2):                    # pin: x and y of node 0, slope free
        mc = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=c))
        mbs.AddObject(CoordinateConstraint(markerNumbers=[gm, mc]))
    mbs.Assemble()
    return SC, mbs, nodes
